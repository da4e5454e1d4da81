"""calib report: PNGs and a self-contained HTML page, atomically; the progress bar."""

from __future__ import annotations

import base64
import io
import re
import sys

import numpy as np
import pytest

import calib
from calib._util.progress import progress
from calib.cli.entry import main
from calib.report.data import compute
from calib.report.page import PLOTS

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory, scara):
    """A SCARA campaign (seed errors, 5x5x1 grid, planar x-y, instrument = base) and its calibration."""
    d = tmp_path_factory.mktemp("report")
    meas = calib.simulate(scara, errors="seed", grid=(5, 5, 1), noise=1e-5, seed=2)
    calib.save_measurements(d / "meas.npz", meas)
    result = calib.identify(scara, meas, components="xy", fix_base=True)
    calib.save_calibration(d / "cal", scara, result)
    return d, result


def test_report_writes_pngs_and_html(calibrated, tmp_path, capsys):
    d, _ = calibrated
    out = tmp_path / "report"
    assert main(["report", "--calibration", str(d / "cal"), "--data", str(d / "meas.npz"), "--out", str(out)]) == 0
    stdout, stderr = capsys.readouterr()
    # no progress bar when stderr is not a TTY: at most the timed stage lines of a slow machine
    assert "report.html" in stdout
    timed = re.compile(r"calib: .*: (running for \d+|done in [\d.]+|running, \d+/\d+ after \d+|done, \d+/\d+ in "
                       r"[\d.]+) s$")
    assert [ln for ln in stderr.splitlines() if not timed.match(ln)] == []
    for name in PLOTS:
        png = (out / f"{name}.png").read_bytes()
        assert png.startswith(PNG_MAGIC) and len(png) > 5000
    page = (out / "report.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and page.count("data:image/png;base64,") == len(PLOTS)
    embedded = page.split("data:image/png;base64,")[1].split('"')[0]
    assert base64.b64decode(embedded) == (out / f"{PLOTS[0]}.png").read_bytes()
    assert "joint1.tx" in page and "reduction" in page
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]  # no temporary left behind


def test_before_and_after_are_the_identifications(calibrated):
    """'before' is computed as the identification starts, 'after' is the calibrated model."""
    d, result = calibrated
    r = compute(d / "cal", d / "meas.npz")
    nb, na = r.norm(r.error_before), r.norm(r.error_after)
    assert np.sqrt(np.mean(nb**2)) == pytest.approx(result.rms_before, rel=1e-9)
    assert np.sqrt(np.mean(na**2)) == pytest.approx(result.rms_after, rel=1e-6, abs=1e-12)


def test_report_with_kabsch_registration(scara, tmp_path):
    meas = calib.simulate(scara, errors="seed", grid=(4, 4, 1))
    calib.save_measurements(tmp_path / "m.npz", meas)
    result = calib.identify(scara, meas)
    calib.save_calibration(tmp_path / "cal", scara, result)
    r = compute(tmp_path / "cal", tmp_path / "m.npz")
    assert np.sqrt(np.mean(r.norm(r.error_before) ** 2)) == pytest.approx(result.rms_before, rel=1e-9)


def test_report_refuses_existing_out_without_force(calibrated, tmp_path, capsys):
    """A report calib wrote is replaced only with --force; a folder holding a user's file never."""
    d, _ = calibrated
    out = tmp_path / "report"
    argv = ["report", "--calibration", str(d / "cal"), "--data", str(d / "meas.npz"), "--out", str(out)]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "--force" in err and "Traceback" not in err
    assert main([*argv, "--force"]) == 0 and (out / "report.html").is_file()
    (out / "keep.txt").write_text("mine")
    capsys.readouterr()
    assert main([*argv, "--force"]) == 2
    err = capsys.readouterr().err
    assert "keep.txt, which calib did not write" in err and (out / "keep.txt").read_text() == "mine"


def test_report_bad_input_is_one_line(calibrated, tmp_path, capsys):
    d, _ = calibrated
    assert main(["report", "--calibration", str(tmp_path / "none"), "--data", str(d / "meas.npz"),
                 "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: ")
    assert not (tmp_path / "r").exists()


def test_missing_matplotlib_says_how_to_install(calibrated, tmp_path, monkeypatch, capsys):
    d, _ = calibrated
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    out = tmp_path / "r"
    assert main(["report", "--calibration", str(d / "cal"), "--data", str(d / "meas.npz"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert 'pip install "calib[plot]"' in err and not out.exists()


def test_core_does_not_import_matplotlib():
    import subprocess

    code = "import sys, calib, calib.cli, calib.report; print('matplotlib' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "False"


class _TTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_draws_only_on_a_tty():
    plain = io.StringIO()
    assert list(progress(range(5), label="work", stream=plain)) == list(range(5))
    assert plain.getvalue() == ""
    tty = _TTY()
    assert list(progress(range(5), label="work", stream=tty, interval=0.0)) == list(range(5))
    text = tty.getvalue()
    assert "work [" in text and "5/5" in text and text.endswith("\r")
    tty = _TTY()
    assert list(progress(iter([1, 2]), label="gen", stream=tty, interval=0.0)) == [1, 2]  # no len()
    assert "gen 2" in tty.getvalue()
