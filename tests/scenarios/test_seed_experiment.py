"""The seed paper's experiment (benchmarks/seed_scara.py) on a reduced grid, and planar (x-y)
identification recovering the identifiable combination exactly."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, benchmark, identified_positions, scara_held_out, true_positions

import calib

BENCH = ROOT / "benchmarks" / "seed_scara.py"


@pytest.fixture(scope="module")
def bench():
    return benchmark("seed_scara").run(small=True)


def _rms(a: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.square(a), axis=0))


def test_full_model_is_exact_and_the_paper_baseline_is_not(bench):
    for name in ("grid", "held-out"):
        full, paper = bench["full"][name], bench["paper"][name]
        assert len(full.after) >= 9
        # calib: noise-free data, exact model: the true robot lands on the targets
        assert np.abs(full.after).max() <= 1e-9
        # before: the Table 2 errors put the end effector centimetres off
        assert np.all(_rms(full.before) > 0.03)
        # the paper's first-order 4-parameter model leaves millimetres (model error, not noise)
        assert np.all(_rms(paper.after) > 1e-3)
        assert np.all(_rms(paper.after) > 1e5 * _rms(full.after))
    assert bench["failed"]["full"] == 0


def test_paper_normal_matrix_is_singular_and_reported(bench):
    model = bench["paper_model"]
    notes = " ".join(model.notes)
    assert "rank 3" in notes and "eps_x2 absorbed by eps_x1 x+1" in notes and "eps_y2 absorbed by eps_y1 x+1" in notes
    # pinv's minimum-norm split of the identical columns
    assert model.eps_x[0] == pytest.approx(model.eps_x[2]) and model.eps_y[0] == pytest.approx(model.eps_y[2])
    assert "np.linalg.pinv" in bench["report"]


@pytest.mark.parametrize("sigma", [10e-6, 50e-6])
def test_noisy_path_against_cramer_rao(bench, sigma):
    """Held-out errors with noise: at the bound computed at the estimate, and above the bound at
    the exactly-parallel truth by about sqrt(10 / 6) (see the benchmark's notes)."""
    e = bench["noisy"][sigma]["held-out"]
    rms = _rms(e.after)
    assert np.all(rms / e.crb_estimate > 0.7) and np.all(rms / e.crb_estimate < 1.4)
    assert np.all(rms / e.crb > 0.8) and np.all(rms / e.crb < 1.8)


def test_benchmark_script_runs_and_writes_the_table(tmp_path):
    out = tmp_path / "table.md"
    r = subprocess.run([sys.executable, str(BENCH), "--small", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "| way |" in r.stdout and "99.8 %" in r.stdout
    assert out.read_text().strip() == r.stdout.strip()


@pytest.mark.parametrize("fix_base", [True, False])
def test_planar_xy_identification_is_exact(scara, fix_base):
    """Noise-free planar data (components='xy'): what x and y determine is recovered exactly;
    predictions at held-out poses (same quill height) match the truth to 1e-9 m in x and y."""
    meas = calib.simulate(scara, errors="seed", grid=(6, 6, 1))
    result = calib.identify(scara, meas, components="xy", fix_base=fix_base)
    assert result.components == "xy"
    assert result.rms_after < 1e-12
    qh = scara_held_out(scara, 50, seed=1)
    d = identified_positions(scara, result, qh)[:, :2] - true_positions(scara, meas, qh)[:, :2]
    assert np.abs(d).max() <= 1e-9
