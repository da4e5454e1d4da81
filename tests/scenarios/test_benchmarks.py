"""The issue-11 benchmarks run (a test keeps each from rotting): ``benchmarks/scaling.py --small`` prints its table,
and ``benchmarks/vs_figaroh.py`` runs its calib side and reads FIGAROH's example data (FIGAROH itself
is optional). No timing is asserted."""

from __future__ import annotations

import hashlib
import importlib.util
import re

import pytest
from conftest import ROOT, benchmark

BENCH = ROOT / "benchmarks"


def test_scaling_small_prints_every_row(capsys):
    assert benchmark("scaling").main(["--small"]) == 0
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line.startswith(("scara ", "ur5 "))]
    fits = [r for r in rows if r[1] in ("full", "auto")]
    assert len(fits) == 4  # 2 robots x 2 models x 1 size
    for r in fits:
        if "refused:" not in r:
            assert float(r[3]) > 0 and float(r[5]) > 0  # a time and a peak memory
            assert float(r[7]) < 100  # rms after [um]: the fit reached the 20 um noise
    assert sum(r[-1] == "/s" for r in rows) == 2  # one compensation rate per robot


def test_vs_figaroh_calib_side_on_a_small_campaign(tmp_path):
    bench = benchmark("vs_figaroh")
    case = bench.simulated_case("ur5", "ur5", "tool0", 40, 1, tmp_path)
    fold = case.folds[0]
    seconds, result = bench.calib_fit(case, fold, "full")
    fit = bench.calib_score(case, fold, result, seconds)
    assert fit.evaluations > 0 and fit.train < 5 * bench.NOISE and bench._rms(fit.held_out) < 5 * bench.NOISE


def test_vs_figaroh_example_data_are_figaroh_s_files_in_its_folds(tmp_path):
    """The shipped UR10 and TIAGo files are FIGAROH's (the sha256 of its protocol files), split as
    its protocols split them: 5 folds of the 23 UR10 poses, one TIAGo session against three others."""
    bench = benchmark("vs_figaroh")
    sha = {"ur10-camera/calibration.csv": "31d5a3d56cbb5ea3f69775a3f2620bbe31cb750e68c6a2258ed585c3f01cdfd6",
           "tiago-mocap/qualisys_2021-11-30_static_postures.csv":
               "b6c0051e20c6a077a6d2cf64ba912996945bbb85d6860cd6cea7d8ff65b1b9af",
           "tiago-mocap/qualisys_2021-11-26_static_postures.csv":
               "7c986df711757c4d31d8bb6db34b354f72318a78673dac280fd3a14abc5460a0",
           "tiago-mocap/qualisys_2021-11-30-1403_static_postures.csv":
               "e44c678fbbc1fbc852107b0fe6793470dbf3a7cef77ddf5faa25c9e4ff4cb503",
           "tiago-mocap/qualisys_2021-11-30-1504_static_postures.csv":
               "cc19eaa74fe8b74be28d758424ef4acd18f516dc59e40754b37d87f8592fbb84"}
    for rel, digest in sha.items():
        assert hashlib.sha256((bench.DATA / rel).read_bytes()).hexdigest() == digest, rel
    ur10 = bench.ur10_case(bench.DATA / "ur10-camera", tmp_path)
    held = sorted(i for f in ur10.folds for i in range(len(f.held_out.q)))
    assert len(ur10.folds) == 5 and len(held) == 23 and ur10.pose
    assert all(len(f.train.q) + len(f.held_out.q) == 23 for f in ur10.folds)
    tiago = bench.tiago_case(bench.DATA / "tiago-mocap", tmp_path)
    (fold,) = tiago.folds
    assert (len(fold.train.q), len(fold.held_out.q)) == (37, 62 + 63 + 59) and not tiago.pose


def test_vs_figaroh_reports_a_missing_data_folder(tmp_path, capsys, monkeypatch):
    bench = benchmark("vs_figaroh")
    monkeypatch.setattr(bench, "FIGAROH_ERROR", "not installed (test)")
    assert bench.main(["--case", "examples", "--data", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.count("skipped") == 2 and "calibration.csv" in out and "qualisys" in out


@pytest.mark.skipif(importlib.util.find_spec("figaroh") is None, reason="figaroh (bench extra) not installed")
def test_figaroh_is_driven_on_a_small_campaign(tmp_path):
    """FIGAROH with its examples' residual on a tiny simulated campaign (no timing asserted)."""
    bench = benchmark("vs_figaroh")
    case = bench.simulated_case("ur5", "ur5", "tool0", 25, 1, tmp_path)
    fits = bench.run_case(case, 1, tmp_path)
    (fit,) = fits["FIGAROH full_params"]
    assert isinstance(fit, bench.Fit), fit
    assert fit.evaluations > 0 and bench._rms(fit.held_out) < 5 * bench.NOISE
    (mine,) = fits["calib full"]
    assert bench._rms(mine.held_out) < 5 * bench.NOISE
    per_call = bench.cost_calls(case, tmp_path, rounds=1, calls=1)
    assert per_call["examples"] > 0 and per_call["earlier"] > 0


def test_verify_benchmark_runs_small(capsys):
    """benchmarks/verify.py on one seed: the calibration holds without the drift, and the drift is named."""
    assert benchmark("verify").main(["--seeds", "1", "--runs", "0"]) == 0
    out = capsys.readouterr().out
    assert "no drift: 1 of 1 hold" in out and "the drifted joint's zero offset first 1 of 1" in out


@pytest.mark.filterwarnings("ignore::calib.exceptions.CalibWarning")  # a held-out pose beyond a term's range
def test_across_days_benchmark_runs_small(capsys):
    """benchmarks/across_days.py on one of the UR10 camera folds (the quickest of its cases), and on every 40th
    row of the tracker series by day (its days read from the file's Timestamp column)."""
    assert benchmark("across_days").main(["--cases", "camera,tracker", "--folds", "1", "--tracker-rows", "40"]) == 0
    out = capsys.readouterr().out
    assert "FIGAROH's 5 folds" in out and "urdf+T" in out
    assert "(204 rows), held out the other days (94)" in out
    assert re.search(r"default, days .*, days\)", out) and re.search(r"default \(GCV\) .*, gcv\)", out)


@pytest.mark.filterwarnings("ignore::calib.exceptions.CalibWarning")
def test_across_days_oracles_run_small(capsys):
    """benchmarks/across_days.py's four-markers-against-one case on one TIAGo session and the camera's candidates
    held fixed on one fold, with ``--oracle``: the fixed candidate the fold chose (fitted again on its own,
    ``--model full --prior P``) is held out as the default is (to 0.01 mm / mrad), and the TIAGo figures are in
    the millimetres a calibration there misses by, the geometric oracle at marker 1 within 0.2 mm of the default
    or better (the default may keep joint-space terms, which the oracle's candidates lack)."""
    argv = ["--cases", "markers,camera", "--sessions", "1", "--folds", "1", "--oracle"]
    assert benchmark("across_days").main(argv) == 0
    out = capsys.readouterr().out
    row = re.search(r"11-30 15:44 +([\d.]+) +([\d.]+) +([\d.]+) +([\d.]+) +([\d.]+) \(([\d.e-]+)\) \| "
                    r"([\d.]+) \(([\d.e-]+)\)", out)
    assert row, out
    assert all(1.0 < float(v) < 6.0 for v in row.group(1, 2, 3, 4, 5, 7))
    assert float(row.group(5)) <= float(row.group(1)) + 0.2  # both held out at marker 1
    default = re.search(r"  default +([\d.]+) mm +([\d.]+) mrad", out)
    prior = re.search(r"fold 0: chose full ([\d.]+) ", out).group(1)
    fixed = re.search(rf"    full +{prior} +([\d.]+) +([\d.]+) +([\d.]+)", out)
    assert abs(float(fixed.group(1)) - float(default.group(1))) < 0.01
    assert abs(float(fixed.group(2)) - float(default.group(2))) < 0.01
