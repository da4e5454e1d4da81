"""Fleets: a folder of campaigns identified in parallel processes, each as `calib identify` alone would."""

from __future__ import annotations

import csv
import json

import numpy as np
from conftest import without_progress

import calib
from calib.cli.entry import main


def test_fleet_folder_in_two_processes_matches_single_runs(tmp_path, capsys):
    camps = tmp_path / "camps"
    camps.mkdir()
    ur5 = calib.load_robot(robot="ur5")
    for s in (1, 2, 3):
        calib.save_measurements(camps / f"arm{s}.npz", calib.simulate(ur5, 40, noise=2e-5, seed=s))
    (camps / "broken.csv").write_text("garbage")
    (camps / "notes.txt").write_text("not a campaign")
    before = {p.name: p.read_bytes() for p in camps.iterdir()}
    rc = main(["identify", "--robot", "ur5", "--data", str(camps), "--out", str(tmp_path / "fleet"), "--jobs", "2"])
    out, err = capsys.readouterr()
    summary = f"error: 1 of 4 campaigns failed (see {tmp_path / 'fleet'}/fleet.csv)"
    assert rc == 1 and without_progress(err) == [summary]
    assert {p.name: p.read_bytes() for p in camps.iterdir()} == before  # inputs untouched
    rows = list(csv.DictReader(open(tmp_path / "fleet" / "fleet.csv")))
    assert [r["campaign"] for r in rows] == ["arm1", "arm2", "arm3", "broken"]
    assert [r["status"] for r in rows[:3]] == ["ok"] * 3 and rows[3]["status"].startswith("error: ")
    assert "warnings" in rows[0]  # what identify would print, kept per campaign
    assert sorted(p.name for p in (tmp_path / "fleet").iterdir()) == ["arm1", "arm2", "arm3", "calib-manifest.json",
                                                                       "fleet.csv"]
    # the same campaign alone, in this process: the same calibration
    assert main(["identify", "--robot", "ur5", "--data", str(camps / "arm2.npz"), "--out", str(tmp_path / "one")]) == 0
    a = json.loads((tmp_path / "fleet" / "arm2" / "result.json").read_text())
    b = json.loads((tmp_path / "one" / "result.json").read_text())
    np.testing.assert_allclose([p["value"] for p in a["parameters"]], [p["value"] for p in b["parameters"]],
                               rtol=0, atol=1e-12)
    assert float(rows[1]["rms_after"]) == b["rms_after"]
    # a fleet output is calib's: --force replaces it, a second time without it is refused
    assert main(["identify", "--robot", "ur5", "--data", str(camps), "--out", str(tmp_path / "fleet"), "--jobs",
                 "1", "--force"]) == 1
    capsys.readouterr()
    assert main(["identify", "--robot", "ur5", "--data", str(camps), "--out", str(tmp_path / "fleet")]) == 2
    assert "already exists" in capsys.readouterr().err


def test_empty_fleet_folder_is_refused(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["identify", "--robot", "ur5", "--data", str(tmp_path / "empty"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "holding no campaign file" in err and not (tmp_path / "o").exists()
