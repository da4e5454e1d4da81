"""``calib report``'s inputs: refusals in one line, the data read as identify read them, pose and
multi-marker data, another robot or unit refused, a hand-broken result.json.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import campaign_csv, copy_calibration, pose_campaign, refused, save_npz, snapshot

import calib
import calib._util.files
import calib.report.page
from calib.cli.entry import main


def _no_plots(monkeypatch):
    """The report's PNGs are not what these tests check: draw none (each costs about 0.3 s)."""
    for name in calib.report.page.PLOTS:
        monkeypatch.setitem(calib.report.page._PLOTTERS, name, lambda d: b"")


@pytest.mark.parametrize("case, needle", [("no_folder", "no such calibration folder"), ("no_data", "no such file"),
                                          ("nan_data", "NaN or inf"), ("exists", "already exists")])
def test_report_refusals(case, needle, calibration, tmp_path, capsys, truth):
    cal = copy_calibration(calibration, tmp_path / "cal")
    data, out = tmp_path / "m.npz", tmp_path / "rep"
    meas = truth[0]
    q = meas.q.copy()
    if case == "nan_data":
        q[2, 0] = np.nan
    save_npz(data, q, meas.position)
    if case == "no_folder":
        cal = tmp_path / "none"
    elif case == "no_data":
        data = tmp_path / "none.npz"
    elif case == "exists":
        out.mkdir()
    before = snapshot(tmp_path)
    refused(capsys, ["report", "--calibration", str(cal), "--data", str(data), "--out", str(out)], needle)
    assert out.exists() == (case == "exists") and snapshot(tmp_path) == before


def test_report_reads_the_data_as_identify_did(tmp_path, capsys, scara_robot, truth):
    """A mm/degree CSV that identify read with --units mm --angles deg: report read metres and
    radians ('after 1.6e+06 mm', exit 0). It now reuses result.json's data_options."""
    meas = truth[0]
    data, cal, rep = tmp_path / "m.csv", tmp_path / "cal", tmp_path / "rep"
    data.write_text(campaign_csv(meas, scara_robot.chain_names, "mm", "deg", scara_robot))
    assert main(["identify", "--robot", "scara", "--data", str(data), "--out", str(cal), "--units", "mm",
                 "--angles", "deg", "--model", "full"]) == 0
    result = calib.CalibrationResult.load(cal / "result.json")
    assert result.data_options == {"units": "mm", "angles": "deg"}
    capsys.readouterr()
    assert main(["report", "--calibration", str(cal), "--data", str(data), "--out", str(rep)]) == 0
    out = capsys.readouterr().out
    r = calib.report.data.compute(cal, data)
    rms_after = float(np.sqrt(np.mean(r.norm(r.error_after) ** 2)))
    assert rms_after == pytest.approx(result.rms_after, rel=1e-6, abs=1e-12) and rms_after < 1e-9
    assert "after" in out and "e+0" not in out
    # an explicit --units overrides (and is then refused by identify's unit checks, not silently wrong)
    with pytest.raises(calib.DataError, match="millimetres"):
        calib.report.data.compute(cal, data, units="m")


@pytest.mark.parametrize("kind", ["pose", "markers"])
def test_report_handles_pose_and_multi_marker_data(kind, tmp_path, capsys, ur5):
    """Before: 'nominal URDF does not match ... wrong --urdf?' for every pose or marker campaign."""
    meas = pose_campaign(ur5, 40, seed=3, n_markers=2 if kind == "markers" else 1, pose=kind == "pose")
    result = calib.identify(ur5, meas, model="full")
    data, cal, rep = tmp_path / "m.npz", tmp_path / "cal", tmp_path / "rep"
    calib.save_measurements(data, meas)
    calib.save_calibration(cal, ur5, result)
    assert main(["report", "--calibration", str(cal), "--data", str(data), "--out", str(rep)]) == 0
    out = capsys.readouterr().out
    r = calib.report.data.compute(cal, data)
    rms_b = float(np.sqrt(np.mean(r.norm(r.error_before) ** 2)))
    rms_a = float(np.sqrt(np.mean(r.norm(r.error_after) ** 2)))
    assert rms_a < 1e-9 < 1e-3 < rms_b
    page = (rep / "report.html").read_text()
    # round 3, item 13: no blank accuracy.png placeholder; the page says why it has none
    assert not (rep / "accuracy.png").exists() and "accuracy.png" not in out
    assert "accuracy.png: not drawn: the predicted-accuracy map is of the position of one point" in page
    if kind == "pose":
        assert r.rotation_after.max() < 1e-9 < 1e-4 < r.rotation_before.max()
        assert "orientation error RMS before" in out and "orientation error RMS" in page
    else:
        assert len(r.measured) == 80 - 10 and set(r.marker.tolist()) == {1, 2}
        assert "marker 2: RMS before / after (30 points)" in page and "2 markers" in out


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda d: [1, 2], "expected a JSON object"),
        (lambda d: {**d, "instrument_T_base": [[1, 0, 0], [0, 1, 0]]}, "instrument_T_base"),
        (lambda d: {**d, "instrument_T_base": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]},
         "not a rigid transform"),
        (lambda d: {**d, "parameters": "many"}, "parameters must be"),
        (lambda d: {**d, "parameters": [{**d["parameters"][0], "value": "0.1"}] + d["parameters"][1:]},
         "must be a finite number"),
        (lambda d: {**d, "parameters": d["parameters"][:-2]}, "parameters do not match"),
        (lambda d: {**d, "n_markers": "two"}, "n_markers must be an integer"),
        (lambda d: {**d, "n_markers": 3}, "measured_point_2"),
        (lambda d: {**d, "measurement": "laser"}, "measurement must be"),
        (lambda d: {**d, "components": 7}, "components must be"),
        (lambda d: {k: v for k, v in d.items() if k != "rms_after"}, "rms_after"),
        (lambda d: {**d, "unexpected": 1}, "unexpected"),
        (lambda d: {**d, "data_options": {"units": "furlong"}}, "data_options"),
        (lambda d: {**d, "urdf_path": 5}, "urdf_path"),
        (lambda d: {**d, "joint_ranges": {"joint1": "wide"}}, "joint_ranges"),
        (lambda d: {**d, "identifiability": {"absorbed_by": {"tool.y": 3}}}, "identifiability.absorbed_by"),
    ],
)
def test_hand_broken_result_json_is_one_line(edit, needle, calibration, tmp_path, capsys, truth):
    """A hand-edited result.json gave a traceback in report and compensate."""

    cal = copy_calibration(calibration, tmp_path / "cal")
    d = json.loads((cal / "result.json").read_text())
    (cal / "result.json").write_text(json.dumps(edit(d)))
    data, targets = tmp_path / "m.npz", tmp_path / "t.npz"
    save_npz(data, truth[0].q, truth[0].position)
    np.savez(targets, position=np.array([[0.5, 0.2, 0.0]]))
    before = snapshot(tmp_path)
    refused(capsys, ["report", "--calibration", str(cal), "--data", str(data), "--out", str(tmp_path / "r")], needle)
    refused(capsys, ["compensate", "--calibration", str(cal), "--targets", str(targets), "--out",
                     str(tmp_path / "c.npz")], needle)
    assert snapshot(tmp_path) == before


def test_multi_marker_rms_is_identifys_in_the_report(tmp_path, capsys, ur5, monkeypatch):
    from conftest import pose_campaign

    _no_plots(monkeypatch)
    meas = pose_campaign(ur5, 40, seed=3, n_markers=2)
    pos = meas.position + np.random.default_rng(4).normal(0, 30e-6, meas.position.shape)
    meas = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=pos)
    result = calib.identify(ur5, meas, model="full")
    data, cal = tmp_path / "m.npz", tmp_path / "cal"
    calib.save_measurements(data, meas)
    calib.save_calibration(cal, ur5, result)
    assert main(["report", "--calibration", str(cal), "--data", str(data), "--out", str(tmp_path / "rep")]) == 0
    out = capsys.readouterr().out
    r = calib.report.data.compute(cal, data)
    after = r.pose_norm(r.error_after)
    assert float(np.sqrt(np.mean(after**2))) == pytest.approx(result.rms_after, rel=1e-9)
    assert float(after.max()) == pytest.approx(result.max_after, rel=1e-9)
    from calib._util.text import length

    assert f"after {length(result.rms_after)} (max {length(result.max_after)})" in out


def test_report_refuses_another_robot_and_another_unit(tmp_path, capsys, ur5, monkeypatch):
    _no_plots(monkeypatch)
    meas = calib.simulate(ur5, 30, noise=20e-6, seed=2)
    mm = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.position * 1e3)
    calib.save_measurements(tmp_path / "mm.csv", mm)
    calib.save_measurements(tmp_path / "m.csv", meas)
    cal = tmp_path / "cal"
    assert main(["identify", "--robot", "ur5", "--data", str(tmp_path / "mm.csv"), "--units", "mm", "--model", "full",
                 "--out", str(cal)]) == 0
    capsys.readouterr()
    ur10 = calib.robot.known_robots()["ur10"]
    base = ["report", "--calibration", str(cal), "--data", str(tmp_path / "mm.csv")]
    refused(capsys, [*base, "--urdf", str(ur10), "--out", str(tmp_path / "r1")],
            "is not the calibration's nominal URDF", "--other-urdf")
    assert main([*base, "--urdf", str(ur10), "--other-urdf", "--out", str(tmp_path / "r2")]) == 0
    assert main([*base, "--urdf", str(cal / "nominal.urdf"), "--out", str(tmp_path / "r3")]) == 0
    capsys.readouterr()
    refused(capsys, ["report", "--calibration", str(cal), "--data", str(tmp_path / "m.csv"), "--out",
                     str(tmp_path / "r4")], "metres read as millimetres", "--units mm")
    assert not (tmp_path / "r1").exists() and not (tmp_path / "r4").exists()


def test_report_on_data_without_their_payload_says_so(tmp_path, capsys, monkeypatch):
    """Round 3, item 9: `calib report` of a calibration with compliance (fitted at 0 .. 5 kg) on the
    same data without their payload column predicted every pose unloaded (141.7 um instead of 35.3)
    without a word: a warning line now; with the payload, none."""
    _no_plots(monkeypatch)
    ur10 = calib.load_robot(robot="ur10", tool="tool0")
    meas = calib.simulate(ur10, 80, noise=2e-5, seed=3, compliance={"shoulder_lift_joint": 5e-6, "elbow_joint": 8e-6},
                          payload_range=(0.0, 5.0))
    calib.save_calibration(tmp_path / "cal", ur10, calib.identify(ur10, meas, model="full", terms="compliance"))
    calib.save_measurements(tmp_path / "with.npz", meas)
    save_npz(tmp_path / "without.npz", meas.q, meas.position, names=meas.joint_names)
    for name, warned in (("with", False), ("without", True)):
        assert main(["report", "--calibration", str(tmp_path / "cal"), "--data", str(tmp_path / f"{name}.npz"),
                     "--out", str(tmp_path / f"rep_{name}")]) == 0
        err = capsys.readouterr().err
        assert ("has no payload column, but the calibration's compliance was fitted carrying" in err) == warned, err


def test_report_checks_the_units_it_reads_as_identify_does(tmp_path, capsys, monkeypatch):
    """Round 3, item 7: `calib report --angles deg` on the shipped camera data (radians) printed
    "before 295 mm, after 1.458 m", exit 0: the report now runs identify's check of the result on
    what it read, and names the likely cause; read as identify read them, no warning."""
    from conftest import ROOT

    _no_plots(monkeypatch)
    cam = ROOT / "data" / "ur10-camera"
    assert main(["identify", "--urdf", str(cam / "ur10_robot.urdf"), "--tool", "wrist_3_link", "--data",
                 str(cam / "calibration.csv"), "--out", str(tmp_path / "cal")]) == 0
    capsys.readouterr()
    argv = ["report", "--calibration", str(tmp_path / "cal"), "--data", str(cam / "calibration.csv"), "--out"]
    assert main([*argv, str(tmp_path / "rep")]) == 0
    assert "warning" not in capsys.readouterr().err
    refused(capsys, [*argv, str(tmp_path / "deg"), "--angles", "deg"], "the calibrated model misses",
            "1 % of the reach", "radians read as degrees", "read with --units m, --angles deg")
    assert not (tmp_path / "deg").exists()
