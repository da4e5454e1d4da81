"""The issue-11 benchmarks run (STYLE.md 12): ``benchmarks/scaling.py --small`` prints its table,
and ``benchmarks/vs_figaroh.py`` runs its calib side (FIGAROH is optional). No timing is asserted."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_scaling_small_prints_every_row(capsys):
    assert _load("scaling").main(["--small"]) == 0
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line.startswith(("scara ", "ur5 "))]
    fits = [r for r in rows if r[1] in ("full", "auto")]
    assert len(fits) == 4  # 2 robots x 2 models x 1 size
    for r in fits:
        if "refused:" not in r:
            assert float(r[3]) > 0 and float(r[5]) > 0  # a time and a peak memory
            assert float(r[7]) < 100  # rms after [um]: the fit reached the 20 um noise
    assert sum(r[-1] == "/s" for r in rows) == 2  # one compensation rate per robot


def test_vs_figaroh_calib_side_on_a_small_campaign():
    bench = _load("vs_figaroh")
    c = bench.simulated("ur5", "ur5", "tool0", 40, seed=1)
    fit = bench.fit_calib(c, "full")
    assert isinstance(fit, bench.Fit), fit
    assert fit.evaluations > 0 and fit.residual < 5 * bench.NOISE and fit.held_out < 5 * bench.NOISE


def test_vs_figaroh_reports_a_missing_data_folder(tmp_path, capsys, monkeypatch):
    bench = _load("vs_figaroh")
    monkeypatch.setattr(bench, "FIGAROH_ERROR", "not installed (test)")
    assert bench.main(["--case", "ur10-camera", "--data", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "skipped" in out and "calibration.csv" in out


@pytest.mark.skipif(importlib.util.find_spec("figaroh") is None, reason="figaroh (bench extra) not installed")
def test_figaroh_is_driven_on_a_small_campaign():
    bench = _load("vs_figaroh")
    c = bench.simulated("ur5", "ur5", "tool0", 40, seed=1)
    fit = bench.fit_figaroh(c)
    assert fit.evaluations > 0 and fit.held_out < 5 * bench.NOISE
