"""The real UR10 camera data (23 samples, millimetre noise): the automatic choice is not worse
than base+tool only on held-out splits, and the command line reads the CSV as it is."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT, benchmark

from calib.cli.entry import main

DATA = ROOT / "data" / "ur10-camera"
SPLITS = 6

pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason="data/ur10-camera not found")


def test_auto_not_worse_than_base_tool_on_held_out_splits():
    """The whole default pipeline on the training poses alone (benchmarks/realdata.py), never refused,
    predicts the held-out poses no worse than fitting only the instrument and tool frames."""
    bench = benchmark("realdata")
    robot, meas = bench.load("position")
    rng = np.random.default_rng(0)
    rms = {"base-tool": [], "full": [], "auto": []}
    for _ in range(SPLITS):
        perm = rng.permutation(len(meas))
        e = bench.split_errors(robot, meas, np.sort(perm[:16]), np.sort(perm[16:]))
        for name in rms:
            rms[name].append(e[name][0])
    mean = {k: float(np.mean(v)) for k, v in rms.items()}
    assert np.all(np.isfinite(list(mean.values()))), mean  # nothing refused
    assert mean["full"] > mean["base-tool"]  # the full unregularised model overfits these data
    assert mean["auto"] <= 1.05 * mean["base-tool"], mean


def test_cli_identifies_the_csv_with_pose_data(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["identify", "--urdf", str(DATA / "ur10_robot.urdf"), "--tool", "wrist_3_link",
                 "--data", str(DATA / "calibration.csv"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "model selection, scored by generalised cross-validation" in text and "<- chosen" in text
    assert "the whitened pose error" in text  # pose data: position and rotation rows compared
    d = json.loads((out / "result.json").read_text())
    assert d["measurement"] == "pose" and d["model_selection"]["model"] == d["model"]
    assert d["rotation_rms_after"] < d["rotation_rms_before"]
    assert d["prediction_std_rms"] > 0
    chosen = [c for c in d["model_selection"]["candidates"]
              if (c["model"], c["prior"]) == (d["model"], d["prior"])][0]
    assert d["model_selection"]["scoring"] == "gcv" and "whitened pose error" in d["model_selection"]["scored_by"]
    geometric = [c for c in d["model_selection"]["candidates"] if c["cv_pose_rms"] and not c["terms"]]
    least = min(c["cv_pose_rms"] for c in geometric)
    assert chosen["cv_pose_rms"] <= 1.01 * least  # within 1 % of the least held-out pose error: the simplest
    assert not [c for c in geometric if c["cv_pose_rms"] <= 1.01 * least and c["model"] == "full"
                and c["prior"] > chosen["prior"]]


def test_benchmark_runs(capsys):
    assert benchmark("realdata").main(["--splits", "1"]) == 0
    assert "automatic choice" in capsys.readouterr().out


def test_laser_tracker_benchmark_runs(capsys):
    """benchmarks/laser_tracker.py on 300 rows of the shipped tracker file: the full model predicts
    held-out poses better than base + tool (the README of the data: 0.83 against 0.44 mm)."""
    mod = benchmark("laser_tracker")
    assert mod.main(["--rows", "300", "--splits", "1"]) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: float(line.split()[1]) for line in out.splitlines()
            if line.split() and line.split()[0] in mod.METHODS and not line.startswith("auto chose")}
    assert rows["full"] < 0.8 * rows["base-tool"] and "auto chose" in out, out
