"""``calib demo``: the README's first quick-start line runs the main job end to end, and .ci/run runs the
README's two quick-start lines as they are."""

from __future__ import annotations

import json

import numpy as np
from conftest import ROOT

from calib.cli.entry import main


def test_demo_writes_every_output_and_says_where(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for name in ("scara_meas.npz", "calibration", "targets.npz", "commands.npz", "report.html"):
        assert name in printed, printed
    result = json.loads((out / "calibration" / "result.json").read_text())
    assert result["warnings"] == []
    assert result["rms_before"] > 10e-3 and result["rms_after"] < 60e-6  # 17 mm before; 20 um noise after
    commands = np.load(out / "commands.npz")
    assert commands["converged"].all() and commands["residual"].max() < 1e-5
    assert (out / "report" / "report.html").stat().st_size > 10_000
    assert main(["demo", "--out", str(out)]) == 2  # calib's own output: replaced only with --force
    assert "use --force" in capsys.readouterr().err


def test_ci_runs_the_readme_quick_start_lines():
    readme = (ROOT / "README.md").read_text()
    start = readme.index("## Quick start")
    block = readme[start:readme.index("\n## ", start + 1)]
    lines = [line.strip() for line in block.splitlines() if line.startswith("    ")]
    assert len(lines) == 2, lines
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert all(line in ci for line in lines), (lines, ci)
