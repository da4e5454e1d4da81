"""Bad input, round 2 (issue 19): what a new user broke in the new commands.

Same contract as tests/test_bad_input.py: a refusal is exit code 2 and one line ``error: ...``; a
result that may be wrong gets one line ``warning: ...``, kept in result.json's ``warnings``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import refused, snapshot

import calib
from calib.cli import main

SCARA = calib.robot.ROBOTS_DIR / "scara.urdf"


# -- 1. --force never replaces a user's file derived from a calib file ----------------------------------------


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_force_never_replaces_a_changed_copy_of_a_calib_file(suffix, tmp_path, capsys):
    out = tmp_path / f"plan{suffix}"
    argv = ["simulate", "--robot", "scara", "--poses", "8", "--out", str(out)]
    assert main(argv) == 0
    assert main([*argv, "--seed", "3", "--force"]) == 0  # calib's own, unchanged: replaced
    day1 = tmp_path / f"day1{suffix}"
    if suffix == ".npz":
        d = dict(np.load(out))
        d["position"] = d["position"] + 1e-3  # the user's measurements, the mark copied along
        np.savez(day1, **d)
    else:
        lines = out.read_text().splitlines(keepends=True)
        lines[2] = lines[2].replace(",", ",1", 1)  # a row edited by hand
        day1.write_text("".join(lines))
    before = snapshot(tmp_path)
    capsys.readouterr()
    refused(capsys, ["simulate", "--robot", "scara", "--out", str(day1), "--force"],
            "does not match its content", "whatever --force")
    assert snapshot(tmp_path) == before
