"""Lazy public names (PEP 562): ``import calib`` and ``calib --help`` load no numerical stack, and
every public name still resolves to what the eager imports gave."""

from __future__ import annotations

import subprocess
import sys

import calib

HEAVY = ("pinocchio", "scipy", "numpy")


def _loaded_after(code: str) -> list[str]:
    out = subprocess.run(
        [sys.executable, "-c", f"import sys\n{code}\nprint(' '.join(sorted(sys.modules)))"],
        capture_output=True, text=True, check=True,
    ).stdout.split()
    return [m for m in HEAVY if m in out]


def test_import_calib_loads_no_numerical_stack():
    assert _loaded_after("import calib") == []


def test_cli_help_loads_no_numerical_stack():
    code = "from calib.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass"
    assert _loaded_after(code) == []


def test_every_public_name_resolves():
    for name in calib.__all__:
        assert getattr(calib, name) is not None
    assert set(calib.__all__) <= set(dir(calib))


def test_functions_named_like_their_modules_stay_functions():
    from calib.report.text import summary as summary_function

    assert callable(calib.simulate) and calib.simulate.__name__ == "simulate"
    assert calib.summary is summary_function
    assert calib.robot.ROBOTS_DIR.is_dir()  # submodules stay reachable as attributes


def test_unknown_attribute_raises_attribute_error():
    try:
        calib.no_such_name  # noqa: B018
    except AttributeError as e:
        assert "no_such_name" in str(e)
    else:
        raise AssertionError("calib.no_such_name resolved")
