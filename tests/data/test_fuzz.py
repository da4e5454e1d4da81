"""Property tests: the loaders and the command line either succeed or refuse cleanly.

Clean means a :class:`calib.CalibError` (exit code 2 on the command line, one ``error:`` line) or,
for argparse, ``SystemExit(2)`` with a usage message; never another exception or a traceback.
Seeded (``derandomize``) and bounded so the file runs in seconds.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import calib
from calib.cli.entry import main
from calib.robot import robot_from_xml

SCARA_TEXT = (calib.robot.ROBOTS_DIR / "scara.urdf").read_text()
FUZZ = settings(max_examples=80, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

# -- measurements -------------------------------------------------------------------------------------

_dtypes = st.sampled_from(["f8", "f4", "i4", "u1", "c16", "?", "U8", "S8", "O"])
_shapes = st.one_of(st.just(()), hnp.array_shapes(min_dims=1, max_dims=3, min_side=0, max_side=6))


@st.composite
def _array(draw):
    dtype, shape = draw(_dtypes), draw(_shapes)
    if dtype == "O":
        return np.array([draw(st.integers()) for _ in range(int(np.prod(shape)))] or [None], dtype=object)
    if dtype in ("f8", "f4", "c16"):
        elems = st.floats(allow_nan=True, allow_infinity=True, width=32 if dtype == "f4" else 64)
        if dtype == "c16":
            elems = st.complex_numbers(allow_nan=True, allow_infinity=True)
        return draw(hnp.arrays(dtype, shape, elements=elems))
    if dtype in ("U8", "S8"):
        names = st.sampled_from(["joint1", "joint2", "joint3", "", "x"])
        return draw(hnp.arrays(dtype, shape, elements=names.map(lambda s: s if dtype == "U8" else s.encode())))
    return draw(hnp.arrays(dtype, shape))


@st.composite
def _campaign_arrays(draw):
    """npz contents: mostly the right keys with random arrays, sometimes a valid campaign."""
    if draw(st.booleans()):
        n = draw(st.integers(0, 8))
        rng = np.random.default_rng(draw(st.integers(0, 2**16)))
        arrays = {"q": rng.uniform(-1, 1, (n, 3)), "joint_names": np.array(["joint1", "joint2", "joint3"]),
                  "position": rng.normal(size=(n, 3))}
        key = draw(st.sampled_from(["q", "joint_names", "position", "none"]))
        if key != "none":
            arrays[key] = draw(_array())
        return arrays
    keys = draw(st.lists(st.sampled_from(["q", "joint_names", "position", "pose", "true_x", "other"]),
                         unique=True, max_size=5))
    return {k: draw(_array()) for k in keys}


@FUZZ
@given(arrays=_campaign_arrays())
def test_load_measurements_fuzz(arrays):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "m.npz"
        np.savez(path, **arrays)
        before = path.read_bytes()
        try:
            meas = calib.load_measurements(path)
        except calib.CalibError as e:
            assert "\n" not in str(e)
        else:
            assert meas.q.ndim == 2 and np.all(np.isfinite(meas.q))
            assert meas.points.shape == (len(meas), 3) and np.all(np.isfinite(meas.points))
            assert len(meas.joint_names) == meas.q.shape[1]
        assert path.read_bytes() == before


@FUZZ
@given(data=st.binary(max_size=300))
def test_load_measurements_random_bytes(data):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "m.npz"
        path.write_bytes(data)
        with pytest.raises(calib.CalibError):
            calib.load_measurements(path)


# -- URDF -----------------------------------------------------------------------------------------------

_fragments = st.sampled_from([
    "<", ">", "/>", '"', "&", "&amp;", "&x;", "<!DOCTYPE robot>", "<!ENTITY a 'b'>", "<![CDATA[x]]>",
    "<joint", "<link name='z'/>", "type=\"floating\"", "type=\"planar\"", "xyz=\"nan 0 0\"", "xyz=\"1e400 0 0\"",
    "rpy=\"a b c\"", "<axis xyz=\"0 0 0\"/>", "<mimic joint='joint1'/>", "\x00", "\u00e9", "0", "-", " ",
])


@st.composite
def _mutated_urdf(draw):
    text = SCARA_TEXT
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(text)))
        op = draw(st.sampled_from(["insert", "delete", "replace"]))
        if op == "insert":
            text = text[:i] + draw(_fragments) + text[i:]
        elif op == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 40)):]
        else:
            text = text[:i] + draw(_fragments) + text[i + draw(st.integers(1, 10)):]
    return text


@FUZZ
@given(text=st.one_of(_mutated_urdf(), st.text(max_size=200)), tool=st.sampled_from([None, "tool", "link2", "nope"]))
def test_robot_from_xml_fuzz(text, tool):
    try:
        robot = robot_from_xml(text, tool=tool)
    except calib.CalibError as e:
        assert "\n" not in str(e).strip(), str(e)
    else:
        assert robot.model.njoints > 1 and len(robot.chain) >= 1 and np.isfinite(robot.reach)


# -- command line ----------------------------------------------------------------------------------------

_tokens = st.sampled_from([
    "identify", "simulate", "compensate", "robots", "--urdf", "--robot", "--tool", "--data", "--out", "--force",
    "--components", "--fix-base", "--tool-offset", "--strict", "--errors", "--poses", "--grid", "--noise", "--seed",
    "--calibration", "--targets", "--trajectory", "--tol", "--max-iter", "--nominal-joints",
    "scara", "ur5", "nope", "scara.urdf", "m.npz", "out", "c.npz", "xy", "xq", "seed", "random", "3", "0", "-1",
    "1e308", "nan", "6x6x1", "2x2", "0.1,0,0", "1,2", ".", "", "-", "--", "--help", "--version", "tool",
])


@pytest.fixture(scope="module")
def cli_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    (d / "scara.urdf").write_text(SCARA_TEXT)
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["simulate", "--robot", "scara", "--poses", "20", "--out", str(d / "m.npz")]) == 0
    return d


@settings(max_examples=100, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(argv=st.lists(_tokens, max_size=9))
def test_cli_argv_fuzz(argv, cli_dir):
    cwd = os.getcwd()
    inputs = {p: p.read_bytes() for p in cli_dir.iterdir() if p.is_file()}
    os.chdir(cli_dir)
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as e:  # argparse: usage + error (2), or --help / --version (0)
                code = e.code
                assert code in (0, 2), code
                assert code == 0 or "usage:" in err.getvalue()
    finally:
        os.chdir(cwd)
        changed = {p for p, b in inputs.items() if not p.is_file() or p.read_bytes() != b}
        for p in changed:  # replaced on purpose (--force): put the input back for the next example
            if p.is_dir():
                shutil.rmtree(p)
            p.write_bytes(inputs[p])
        for name in ("out", "c.npz"):  # a successful run's output: remove, so that runs stay independent
            p = cli_dir / name
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists() and p not in inputs:
                p.unlink()
    assert "Traceback" not in err.getvalue()
    assert code in (0, 1, 2), (argv, code, err.getvalue())
    if code == 2 and "usage:" not in err.getvalue():
        lines = err.getvalue().strip().splitlines()
        assert lines and lines[-1].startswith("error: ") and len(lines) == 1, err.getvalue()
    assert not changed or "--force" in argv, (argv, changed)  # inputs change only when asked to
    leftovers = [p.name for p in cli_dir.iterdir() if p.name.startswith(".")]
    assert not leftovers, leftovers
