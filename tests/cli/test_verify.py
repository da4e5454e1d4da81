"""``calib verify``: exit 0 holds, 1 changed, 2 bad input (as ``diff``, for a cron job); its files; the
output safety of ``calib identify``; the check read as identify read the calibration's data."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from conftest import benchmark, campaign_csv, refused, snapshot

import calib
from calib.cli.entry import main

NOISE = 20e-6


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A UR10 calibration folder (benchmarks/verify.py's truth, 150 poses), a check of the same robot
    measured from elsewhere, and the same poses after a 0.2 mrad drift of the elbow's zero offset."""
    bench = benchmark("verify")
    robot = calib.load_robot(robot="ur10", tool="tool0")
    x = bench.truth(robot, 1)
    d = tmp_path_factory.mktemp("verify")
    calib.save_measurements(d / "cal.npz", calib.simulate(robot, 150, errors=x, noise=NOISE, seed=1))
    assert main(["identify", "--robot", "ur10", "--tool", "tool0", "--data", str(d / "cal.npz"), "--out",
                 str(d / "cal")]) == 0
    import pinocchio as pin

    moved = pin.SE3(pin.exp3(np.array([0.3, -0.2, 1.1])), np.array([1.0, -0.5, 0.2]))
    same = calib.simulate(robot, 30, errors=x, noise=NOISE, seed=2, instrument_T_base=moved)
    calib.save_measurements(d / "same.npz", same)
    (d / "same.csv").write_text(campaign_csv(same, same.joint_names, units="mm", angles="deg", robot=robot))
    calib.save_measurements(d / "drift.npz", calib.simulate(robot, 30, errors=bench.drifted(robot, x, "elbow_joint"),
                                                            noise=NOISE, seed=2, instrument_T_base=moved))
    return d


def test_holds_exits_0_and_writes_its_files(folder, tmp_path, capsys):
    out = tmp_path / "v"
    assert main(["verify", "--calibration", str(folder / "cal"), "--data", str(folder / "same.npz"),
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "verdict: holds" in text and "the instrument frame fitted on them" in text
    d = json.loads((out / "verify.json").read_text())
    assert d["verdict"] == "holds" and d["n_poses"] == 30 and len(d["errors"]) == 30
    assert d["rms"] == pytest.approx(float(np.sqrt(np.mean(np.square(d["errors"])))), rel=1e-12)
    assert d["expected_rms"] ** 2 == pytest.approx(sum(v**2 for v in d["expected"].values()), rel=1e-9)
    assert d["test"]["p_value"] > 1e-3 and d["suspects"] == []
    rows = (out / "verify.csv").read_text().splitlines()
    assert rows[0].startswith("# written by calib") and rows[1] == "pose,session,error_m,outside" and len(rows) == 32
    svg = ET.fromstring((out / "verify.svg").read_text())
    assert svg.tag.endswith("svg") and len([e for e in svg.iter() if e.tag.endswith("rect")]) == 31
    assert sorted(p.name for p in out.iterdir()) == ["calib-manifest.json", "verify.csv", "verify.json", "verify.svg"]


def test_changed_exits_1_and_says_what_changed(folder, tmp_path, capsys):
    out = tmp_path / "v"
    assert main(["verify", "--calibration", str(folder / "cal"), "--data", str(folder / "drift.npz"),
                 "--out", str(out)]) == 1
    text = capsys.readouterr().out
    assert "verdict: changed" in text and "elbow_joint.ry (zero offset)" in text
    assert "alone brings the check back" in text
    d = json.loads((out / "verify.json").read_text())
    assert d["verdict"] == "changed" and d["suspects"][0]["parameter"] == "elbow_joint.ry"
    assert d["suspects"][0]["unit"] == "rad" and abs(d["suspects"][0]["offset"]) == pytest.approx(2e-4, rel=0.25)


def test_a_csv_check_is_read_as_identify_read_its_data_unless_told(folder, tmp_path, capsys):
    """The calibration's data were an .npz in m and rad: a CSV in mm and degrees needs --units and
    --angles, and is refused (one line, exit 2) as degrees read as radians without them."""
    argv = ["verify", "--calibration", str(folder / "cal"), "--data", str(folder / "same.csv"), "--out"]
    refused(capsys, [*argv, str(tmp_path / "a")], "look like degrees")
    assert not (tmp_path / "a").exists()
    assert main([*argv, str(tmp_path / "b"), "--units", "mm", "--angles", "deg"]) == 0


def test_output_safety_and_bad_input(folder, tmp_path, capsys):
    """An existing output needs --force; a folder calib did not write is never replaced; bad input is
    one line and exit 2 with nothing written; the inputs never change."""
    before = snapshot(folder)
    argv = ["verify", "--calibration", str(folder / "cal"), "--data", str(folder / "same.npz"), "--out"]
    out = tmp_path / "v"
    assert main([*argv, str(out)]) == 0
    refused(capsys, [*argv, str(out)], "--force")
    assert main([*argv, str(out), "--force"]) == 0
    mine = tmp_path / "thesis"
    mine.mkdir()
    (mine / "chapter.tex").write_text("x")
    refused(capsys, [*argv, str(mine), "--force"], "not written by calib")
    assert (mine / "chapter.tex").read_text() == "x"
    refused(capsys, [*argv, str(folder / "cal" / "v")], "inside")
    np.savez(tmp_path / "fixed.npz", q=np.zeros((6, 6)), joint_names=np.array(calib.load_robot(
        robot="ur10", tool="tool0").chain_names), point_id=np.arange(6) % 2)
    refused(capsys, ["verify", "--calibration", str(folder / "cal"), "--data", str(tmp_path / "fixed.npz"), "--out",
                     str(tmp_path / "f")], "fixed-point data")
    assert not (tmp_path / "f").exists()
    refused(capsys, ["verify", "--calibration", str(tmp_path / "nothing"), "--data", str(folder / "same.npz"),
                     "--out", str(tmp_path / "g")], "no such calibration folder")
    assert snapshot(folder) == before
