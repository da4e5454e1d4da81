"""Robots from files and names: unreadable, non-UTF-8 and malformed URDFs refused in one line, the curated
robots' default tools, robots without example-robot-data, the test-only dependency on yourdfpy.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import SCARA_TEXT, identify_refused, refused, save_npz, snapshot

import calib
import calib._util.files
from calib.cli.entry import main


def test_unreadable_urdf(tmp_path, capsys, monkeypatch, truth):
    import builtins

    urdf = tmp_path / "r.urdf"
    urdf.write_text(SCARA_TEXT)
    real = builtins.open

    def deny(file, *a, **k):
        if Path(str(file)).name == "r.urdf":
            raise PermissionError(13, "Permission denied")
        return real(file, *a, **k)

    monkeypatch.setattr(builtins, "open", deny)
    calib.save_measurements(tmp_path / "m.npz", truth[0])
    before = snapshot(tmp_path)
    refused(capsys, ["identify", "--urdf", str(urdf), "--data", str(tmp_path / "m.npz"), "--out",
                      str(tmp_path / "out")], "r.urdf", "cannot read", "Permission denied")
    assert snapshot(tmp_path) == before


def test_urdf_not_utf8(tmp_path, capsys, truth):
    urdf = tmp_path / "r.urdf"
    urdf.write_bytes(SCARA_TEXT.encode() + b"\xff\xfe<!-- latin-1 \xe9 -->")
    calib.save_measurements(tmp_path / "m.npz", truth[0])
    refused(capsys, ["identify", "--urdf", str(urdf), "--data", str(tmp_path / "m.npz"), "--out",
                      str(tmp_path / "out")], "cannot read")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "text, needle",
    [
        ("<robot name='x'><link name='a'>", "malformed XML"),
        ("<robt name='x'/>", "expected <robot>"),
        ("<robot name='x'><link name='a'/></robot>", "no moving joints"),
        (SCARA_TEXT.replace('<link name="link1"/>', ""), "Pinocchio cannot build"),
        (SCARA_TEXT.replace('type="prismatic"', 'type="floating"'), "not revolute, continuous or prismatic"),
        (SCARA_TEXT.replace('<robot name="scara">', '<!DOCTYPE robot SYSTEM "http://evil/x.dtd">\n<robot>'),
         "DTD or entity"),
    ],
    ids=["malformed", "not_robot", "no_moving_joints", "missing_link", "floating_joint", "external_dtd"],
)
def test_bad_urdf(text, needle, tmp_path, capsys, truth):
    urdf = tmp_path / "r.urdf"
    urdf.write_text(text)
    meas = truth[0]
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, meas.q, meas.position), needle, urdf=urdf)


@pytest.mark.parametrize("name", ["kinova", "talos_left_arm"])
def test_every_curated_robot_has_a_default_tool(name):
    if name not in calib.known_robots():
        pytest.skip("example-robot-data not installed")
    robot = calib.load_robot(robot=name)
    assert robot.tool and len(robot.chain) >= 6


def test_robots_without_example_robot_data(capsys, monkeypatch, tmp_path):
    import importlib.metadata

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "distribution", missing)
    cache = calib.robot._example_robot_data_urdfs  # read once per process: the package is gone from here on
    cache.cache_clear()
    monkeypatch.setattr(calib.robot, "_example_robot_data_urdfs", cache.__wrapped__)
    assert main(["robots"]) == 0
    assert "scara" in capsys.readouterr().out
    refused(capsys, ["simulate", "--robot", "ur5", "--out", str(tmp_path / "m.npz")], "unknown robot 'ur5'", "scara")
    assert list(tmp_path.iterdir()) == []


def test_yourdfpy_is_a_test_dependency_only():
    import subprocess
    import sys

    text = (Path(calib.__file__).parents[1] / "pyproject.toml").read_text()
    runtime = text.split("dependencies = [", 1)[1].split("]", 1)[0]
    test_extra = text.split("\ntest = [", 1)[1].split("]", 1)[0]
    assert "numpy" in runtime and "yourdfpy" not in runtime and "yourdfpy" in test_extra
    code = "import sys, calib, calib.cli, calib.report, calib.calibration; print('yourdfpy' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "False"


def test_a_wheel_install_has_the_shipped_scara(tmp_path):
    """Round 3, item 12: a wheel install (`pip install .`, not editable) shipped no robots/scara.urdf,
    so `calib demo` said "unknown robot 'scara'". The wheel now carries robots/*.urdf as data
    (<prefix>/share/calib/robots, one file in the source tree); installed alone into a prefix and run
    from elsewhere, calib finds the SCARA there (.ci/run runs calib demo from a fresh venv)."""
    import importlib.metadata
    import shutil
    import subprocess
    import sys
    import sysconfig

    from conftest import ROOT

    src = tmp_path / "src"  # what the wheel is built from, copied: no build/ left in the source tree
    for name in ("calib", "robots"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    before = importlib.metadata.distribution("calib").read_text("direct_url.json")
    subprocess.run([*pip, "wheel", "--no-deps", "-w", str(tmp_path / "dist"), str(src)], check=True, timeout=300,
                   capture_output=True)
    (wheel,) = (tmp_path / "dist").glob("calib-*.whl")
    # --ignore-installed: into the prefix only, never uninstalling the calib of the running interpreter
    subprocess.run([*pip, "install", "--no-deps", "--no-compile", "--ignore-installed", "--prefix",
                    str(tmp_path / "prefix"), str(wheel)], check=True, timeout=300, capture_output=True)
    assert importlib.metadata.distribution("calib").read_text("direct_url.json") == before  # ours untouched
    site = sysconfig.get_path("purelib", vars={"base": str(tmp_path / "prefix"), "platbase": str(tmp_path / "prefix")})
    code = ("import calib, calib.robot; from calib.cli import main; print(calib.__file__); "
            "print(calib.robot.known_robots()['scara']); "
            "raise SystemExit(main(['simulate', '--robot', 'scara', '--grid', '3x3x1', '--out', 'm.npz']))")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env={"PYTHONPATH": site, "PATH": "/usr/bin:/bin"},
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    where, scara = r.stdout.splitlines()[:2]
    assert Path(where).is_relative_to(tmp_path / "prefix"), where  # the wheel's calib, not the source tree's
    assert Path(scara) == tmp_path / "prefix" / "share" / "calib" / "robots" / "scara.urdf"
    assert (tmp_path / "m.npz").is_file()
