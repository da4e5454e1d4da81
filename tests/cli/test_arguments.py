"""Command-line arguments: argparse refusals in one line with the usage, options that must be positive,
and the progress log when stderr is not a terminal.
"""

from __future__ import annotations

import pytest

from calib.cli.entry import main


def _usage_error(capsys, argv, *needles):
    """argparse refusal: SystemExit(2), usage and one 'error:' line, no traceback."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and "usage:" in err and "Traceback" not in err
    for n in needles:
        assert n in err, (n, err)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["simulate", "--robot", "scara", "--seed", "-1"], "--seed"),
        (["simulate", "--robot", "scara", "--noise", "1e308"], "below 1 m"),
        (["simulate", "--robot", "scara", "--noise", "nan"], "--noise"),
        (["simulate", "--robot", "scara", "--poses", "10000000"], "at most"),
        (["simulate", "--robot", "scara", "--grid", "1000x1000x10"], "at most"),
        (["identify", "--robot", "scara", "--data", "x.npz", "--tool-offset", "1e300,0,0"], "within 10 m"),
        (["identify", "--robot", "scara", "--data", "x.npz", "--tool-offset", "0,nan,0"], "--tool-offset"),
        (["identify", "--urdf", "a.urdf", "--robot", "scara", "--data", "x.npz"], "not allowed with"),
        (["robots", "extra"], "unrecognized"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_arguments(argv, needle, tmp_path, capsys):
    _usage_error(capsys, [*argv, "--out", str(tmp_path / "o")] if argv[0] != "robots" and argv[0] != "frobnicate"
                 else argv, needle)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("value", ["0", "-1"])
@pytest.mark.parametrize("option", [["identify", "--sigma"], ["sockets", "--distance"], ["compensate", "--tol"]])
def test_positive_options_say_the_same_for_zero_and_negative(option, value, capsys):
    with pytest.raises(SystemExit):
        main([option[0], option[1], value])
    assert f"argument {option[1]}: expected a finite number > 0, got '{value}'" in capsys.readouterr().err


def test_progress_is_logged_when_stderr_is_not_a_terminal(tmp_path, capsys, monkeypatch, truth):
    """100 000 poses ran 15 minutes without a line on a non-terminal stderr."""
    import io

    import calib._util.progress

    monkeypatch.setattr(calib._util.progress, "LOG_AFTER", 0.0)
    monkeypatch.setattr(calib._util.progress, "LOG_INTERVAL", 1000.0)
    data = tmp_path / "m.npz"
    calib.save_measurements(data, truth[0])
    assert main(["identify", "--robot", "scara", "--data", str(data), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    for label in ("reading", "checking 30 poses", "registration and identifiability",
                  "identification (model selection and fit)", "cross-validation", "writing"):
        assert f"calib: {label}" in err, (label, err)
    assert "identification (model selection and fit): done in " in err
    log = io.StringIO()
    assert list(calib._util.progress.progress(range(3), label="work", stream=log)) == [0, 1, 2]
    assert log.getvalue().splitlines()[-1].startswith("calib: work: done, 3/3 in ")
    monkeypatch.setattr(calib._util.progress, "LOG_AFTER", 5.0)
    quiet = io.StringIO()
    with calib._util.progress.stage("short", stream=quiet):
        pass
    assert quiet.getvalue() == ""  # short work stays silent: captured output of quick runs is clean


def test_python_m_calib_cli_runs_the_command_line():
    """``python -m calib.cli`` (what benchmarks/engine.py runs) is the ``calib`` script."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "calib.cli", "robots"], capture_output=True, text=True)
    assert r.returncode == 0 and "scara" in r.stdout, r.stderr
