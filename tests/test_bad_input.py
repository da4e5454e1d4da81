"""Bad input, hostile files and nothing lost: the matrix of docs/bad-input.md.

Every refusal: exit code 2 (130 for Ctrl-C), one line ``error: ...`` naming the reason, no
traceback, no output (nor temporary) left behind, inputs byte-identical. Cases already in
tests/test_cli.py (pickled q, missing data/URDF, DTD/entity, unknown/on-base tool, several tips,
unknown joints, bad components, existing output, UR10 data on a UR5) are not repeated here.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import refused, snapshot

import calib
import calib._util.files
from calib._util.output import write_file, write_folder
from calib.cli.entry import main
from calib.exceptions import JointLimitError, OutputError

SCARA = calib.robot.ROBOTS_DIR / "scara.urdf"
SCARA_TEXT = SCARA.read_text()


def _usage_error(capsys, argv, *needles):
    """argparse refusal: SystemExit(2), usage and one 'error:' line, no traceback."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and "usage:" in err and "Traceback" not in err
    for n in needles:
        assert n in err, (n, err)


@pytest.fixture(scope="module")
def scara_robot():
    return calib.load_robot(SCARA)


@pytest.fixture(scope="module")
def truth(scara_robot):
    """A random-error SCARA campaign (30 poses) and the true robot that measured it."""
    meas = calib.simulate(scara_robot, 30, errors="random", seed=1)
    ev = calib.KinematicEvaluator(scara_robot)
    ev.set_parameters(meas.extras["true_parameters"], pin.SE3(meas.extras["true_instrument_T_base"]))
    return meas, ev


def _measure(robot, ev, q, names=None) -> np.ndarray:
    """The true robot's measured point at chain values q (named columns; missing joints at 0)."""
    names = list(names or robot.chain_names)
    full = np.zeros((len(q), len(robot.chain)))
    for c, n in enumerate(names):
        full[:, robot.chain_names.index(n)] = q[:, c]
    return ev.positions(robot.configurations(robot.chain_names, full))


def _save(path, q, position, names=("joint1", "joint2", "joint3")):
    np.savez(path, q=q, joint_names=np.array(names), position=position)


def _identifyrefused(capsys, tmp_path, data_writer, *needles, extra=(), urdf=None):
    """Write the inputs, run identify, assert the refusal and that nothing changed or appeared."""
    data = tmp_path / "data.npz"
    data_writer(data)
    before = snapshot(tmp_path)
    out = tmp_path / "out"
    robot = ["--urdf", str(urdf or SCARA)]
    err = refused(capsys, ["identify", *robot, "--data", str(data), "--out", str(out), *extra], *needles)
    assert not out.exists()
    assert snapshot(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(before)
    return err


# -- 1. input validation: files ------------------------------------------------------------------


def test_data_is_a_folder(tmp_path, capsys):
    (tmp_path / "d.npz").mkdir()
    refused(capsys, ["identify", "--robot", "scara", "--data", str(tmp_path / "d.npz"), "--out",
                      str(tmp_path / "out")], "is a folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz"]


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


def test_npz_zip_bomb_refused_unread(tmp_path, capsys, monkeypatch, truth):
    monkeypatch.setattr(calib._util.files, "MAX_NPZ_BYTES", 1000)
    meas = truth[0]
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, meas.q, meas.position), "GiB once uncompressed")


@pytest.mark.parametrize("dtype", [complex, bool, str])
def test_non_numeric_q(dtype, tmp_path, capsys, truth):
    meas = truth[0]
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, meas.q.astype(dtype), meas.position), "numeric")


def test_object_joint_names(tmp_path, capsys, truth):
    meas = truth[0]

    def write(p):
        np.savez(p, q=meas.q, joint_names=np.array(["joint1", "joint2", "joint3"], dtype=object),
                 position=meas.position)

    _identifyrefused(capsys, tmp_path, write, "pickled or object arrays")


# -- 1. input validation: data ---------------------------------------------------------------------


def test_nan_in_q(tmp_path, capsys, truth):
    meas = truth[0]
    q = meas.q.copy()
    q[4, 1] = np.nan
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, q, meas.position), "q contains NaN or inf",
                     "pose 5 (index 4), joint 'joint2'")


def test_inf_in_position(tmp_path, capsys, truth):
    meas = truth[0]
    pos = meas.position.copy()
    pos[7, 2] = -np.inf
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, meas.q, pos), "position contains NaN or inf",
                     "pose 8 (index 7)")


def test_row_count_mismatch(tmp_path, capsys, truth):
    meas = truth[0]
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, meas.q, meas.position[:-2]), "N x 3", "(28, 3)")


def test_wrong_q_width(tmp_path, capsys, truth):
    meas = truth[0]
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, meas.q[:, :2], meas.position),
                      "q has 2 columns but joint_names has 3 names")


def test_duplicated_joint_names(tmp_path, capsys, truth):
    meas = truth[0]
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, meas.q, meas.position, ("joint1", "joint2", "joint1")),
                      "duplicated", "'joint1'", "valid joint names: joint1, joint2, joint3")


def _wide_limits_campaign(scara_robot, truth):
    """Joint 1 measured over +-1.9 rad, beyond the URDF's +-pi/2; positions from the true robot."""
    meas, ev = truth
    q = meas.q.copy()
    q[:, 0] = np.linspace(-1.9, 1.9, len(q))
    return q, _measure(scara_robot, ev, q)


def test_joint_limits_warn(tmp_path, capsys, scara_robot, truth):
    q, pos = _wide_limits_campaign(scara_robot, truth)
    data, out = tmp_path / "data.npz", tmp_path / "out"
    _save(data, q, pos)
    before = data.read_bytes()
    assert main(["identify", "--urdf", str(SCARA), "--data", str(data), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: joint 'joint1'" in err and "outside its limits [-1.5708, 1.5708] rad" in err
    assert "--strict" in err and "Traceback" not in err
    assert (out / "result.json").is_file() and data.read_bytes() == before
    # the warning is kept with the result, as printed (without its "warning: " prefix)
    kept = json.loads((out / "result.json").read_text())["warnings"]
    assert len(kept) == 1 and f"warning: {kept[0]}" in err and "outside its limits" in kept[0]


def test_joint_limits_strictrefused(tmp_path, capsys, scara_robot, truth):
    q, pos = _wide_limits_campaign(scara_robot, truth)
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, q, pos), "joint 'joint1' = -1.9 rad at pose 1 (index 0)",
                      "outside its limits [-1.5708, 1.5708] rad", extra=["--strict"])
    meas = calib.Measurements(q=q, joint_names=scara_robot.chain_names, position=pos)
    with pytest.raises(JointLimitError) as e:
        calib.data.checks.check_campaign(scara_robot, meas, strict=True)
    assert (e.value.joint, e.value.value, e.value.row) == ("joint1", -1.9, 0)
    assert e.value.lower == pytest.approx(-np.pi / 2) and e.value.upper == pytest.approx(np.pi / 2)


def test_fewer_poses_than_parameters(tmp_path, capsys, truth):
    meas = truth[0]
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, meas.q[:4], meas.position[:4]),
                      "4 poses give 12 measured values", "parameters", "measure")


@pytest.mark.parametrize("fix_base", [False, True])
def test_all_poses_identical(fix_base, tmp_path, capsys, truth):
    """Before: kabsch's 'collinear' message, and with --fix-base a 'successful' fit of one point."""
    meas = truth[0]
    q, pos = np.tile(meas.q[3], (30, 1)), np.tile(meas.position[3], (30, 1))
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, q, pos), "all 30 poses have the same joint values",
                      extra=["--fix-base"] if fix_base else [])


def test_measured_point_does_not_move(tmp_path, capsys, truth):
    meas = truth[0]
    pos = np.tile(meas.position[0], (len(meas), 1))
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, meas.q, pos), "measured point is the same at all 30")


def test_degenerate_campaign_names_what_is_unseen(tmp_path, capsys, scara_robot, truth):
    """Only joint 2 moves: no joint parameter is determined; the message lists what is not."""
    meas, ev = truth
    q = meas.q.copy()
    q[:, 0], q[:, 2] = 0.3, -0.1
    pos = _measure(scara_robot, ev, q)
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, q, pos), "determine no joint parameter",
                      "not determined: ", "joint2.tx", "move every joint")


def test_collinear_campaign(tmp_path, capsys, scara_robot, truth):
    """Only the quill moves: the points are on a line."""
    meas, ev = truth
    q = meas.q.copy()
    q[:, 0], q[:, 1] = 0.3, 0.2
    pos = _measure(scara_robot, ev, q)
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, q, pos), "collinear")


def test_rank_deficient_campaign_notes_unseen_parameters(tmp_path, capsys):
    """The seed's planar grid (quill never moves): identified, with a note naming what it cannot see."""
    data, out = tmp_path / "m.npz", tmp_path / "out"
    assert main(["simulate", "--robot", "scara", "--errors", "seed", "--grid", "6x6x1", "--out", str(data)]) == 0
    capsys.readouterr()
    assert main(["identify", "--robot", "scara", "--data", str(data), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert err.startswith("note: these poses do not determine") and "joint3.rx" in err


def test_positions_in_millimetres(tmp_path, capsys, truth):
    meas = truth[0]
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, meas.q, 1000 * meas.position), "look like millimetres",
                      "--units mm")


def test_prismatic_in_millimetres(tmp_path, capsys, truth):
    meas = truth[0]
    q = meas.q.copy()
    q[:, 2] *= 1000
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, q, meas.position), "prismatic joint 'joint3'",
                      "millimetres")


def test_angles_in_degrees(tmp_path, capsys, truth):
    meas = truth[0]
    q = meas.q.copy()
    q[:, :2] = np.degrees(q[:, :2])
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, q, meas.position), "look like degrees", "--angles deg")


def test_chain_joint_missing_from_data_warns(tmp_path, capsys, scara_robot, truth):
    meas, ev = truth
    q = meas.q[:, :2]
    data, out = tmp_path / "m.npz", tmp_path / "out"
    _save(data, q, _measure(scara_robot, ev, q, ["joint1", "joint2"]), ("joint1", "joint2"))
    assert main(["identify", "--urdf", str(SCARA), "--data", str(data), "--out", str(out)]) == 0
    assert "warning: chain joint 'joint3' is not in the data" in capsys.readouterr().err


BRANCHED = """<?xml version="1.0"?>
<robot name="branched"><link name="base"/><link name="a"/><link name="b"/>
<joint name="ja" type="revolute"><parent link="base"/><child link="a"/><origin xyz="0.3 0 0"/><axis xyz="0 0 1"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
<joint name="jb" type="revolute"><parent link="base"/><child link="b"/><origin xyz="0.1 0 0"/><axis xyz="0 1 0"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>
"""


def test_tool_not_on_the_chain_of_the_data(tmp_path, capsys):
    urdf = tmp_path / "b.urdf"
    urdf.write_text(BRANCHED)
    rng = np.random.default_rng(0)
    _identifyrefused(
        capsys, tmp_path,
        lambda p: np.savez(p, q=rng.uniform(-1, 1, (20, 1)), joint_names=np.array(["ja"]),
                           position=rng.normal(size=(20, 3)) * 0.1),
        "move none of the joints", "tool 'b'", "chain: jb", "data: ja", "--tool",
        extra=["--tool", "b"], urdf=urdf,
    )


# -- 1. input validation: URDF ---------------------------------------------------------------------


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
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, meas.q, meas.position), needle, urdf=urdf)


# -- 2. nothing lost ---------------------------------------------------------------------------------


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
@pytest.mark.parametrize("existing", [False, True])
def test_write_folder_failure_leaves_nothing(exc, existing, tmp_path):
    out = tmp_path / "out"
    if existing:  # an output calib wrote (with its manifest): --force may replace it
        write_folder(out, lambda tmp: (tmp / "old.txt").write_text("previous"))
        previous = snapshot(out)

    def write(tmp):
        (tmp / "half.txt").write_text("half written")
        raise exc

    with pytest.raises(type(exc)):
        write_folder(out, write, force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == (["out"] if existing else [])
    if existing:
        assert snapshot(out) == previous and (out / "old.txt").read_text() == "previous"


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_write_file_failure_leaves_nothing(exc, tmp_path):
    out = tmp_path / "m.npz"
    np.savez(out, **calib._util.output.npz_mark())  # an npz calib wrote: --force may replace it
    previous = out.read_bytes()

    def write(tmp):
        tmp.write_bytes(b"half")
        raise exc

    with pytest.raises(type(exc)):
        write_file(out, write, force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"] and out.read_bytes() == previous


def test_write_folder_final_rename_failure_restores_previous(tmp_path, monkeypatch):
    out = tmp_path / "out"
    write_folder(out, lambda tmp: (tmp / "old.txt").write_text("previous"))
    previous = snapshot(out)
    real = Path.rename

    def rename(self, target):
        if Path(target) == out and self.name.startswith(".out.") and ".old." not in self.name:
            raise OSError(28, "No space left on device")
        return real(self, target)

    monkeypatch.setattr(Path, "rename", rename)
    with pytest.raises(calib.CalibError, match="No space left"):
        write_folder(out, lambda tmp: (tmp / "new.txt").write_text("new"), force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert snapshot(out) == previous


@pytest.mark.parametrize("where", ["solve", "write"])
def test_ctrl_c_returns_130_and_writes_nothing(where, tmp_path, capsys, monkeypatch, truth):
    def interrupt(*a, **k):
        raise KeyboardInterrupt

    if where == "solve":
        monkeypatch.setattr(calib.IdentificationProblem, "solve", interrupt)
    else:  # inside write_folder's callback, after calibrated.urdf was written to the temporary
        monkeypatch.setattr(calib.CalibrationResult, "save", interrupt)
    data, out = tmp_path / "m.npz", tmp_path / "out"
    calib.save_measurements(data, truth[0])
    before = snapshot(tmp_path)
    assert main(["identify", "--robot", "scara", "--data", str(data), "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "interrupted; nothing written" in err and "Traceback" not in err
    assert not out.exists() and snapshot(tmp_path) == before


def test_force_never_deletes_an_input(tmp_path, capsys, truth):
    sub = tmp_path / "campaign"
    sub.mkdir()
    calib.save_measurements(sub / "m.npz", truth[0])
    before = snapshot(tmp_path)
    refused(capsys, ["identify", "--robot", "scara", "--data", str(sub / "m.npz"), "--out", str(sub), "--force"],
             "holds the input")
    refused(capsys, ["identify", "--robot", "scara", "--data", str(sub / "m.npz"), "--out", str(sub / "m.npz"),
                      "--force"], "holds the input")
    urdf = tmp_path / "r.urdf"
    urdf.write_text(SCARA_TEXT)
    before[urdf.name] = urdf.read_bytes()
    refused(capsys, ["simulate", "--urdf", str(urdf), "--out", str(urdf), "--force"], "holds the input")
    assert snapshot(tmp_path) == before


def test_force_never_replaces_the_current_folder(tmp_path, tmp_path_factory, capsys, monkeypatch, truth):
    work = tmp_path / "work"
    work.mkdir()
    (work / "precious.txt").write_text("mine")
    data = tmp_path_factory.mktemp("inputs") / "m.npz"
    calib.save_measurements(data, truth[0])
    monkeypatch.chdir(work)
    before = snapshot(tmp_path)
    for out in (".", str(tmp_path)):
        refused(capsys, ["identify", "--robot", "scara", "--data", str(data), "--out", out, "--force"],
                 "refusing to replace")
    assert snapshot(tmp_path) == before


def test_output_symlink_or_folderrefused(tmp_path, capsys):
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "nowhere")
    refused(capsys, ["simulate", "--robot", "scara", "--out", str(link), "--force"], "symbolic link")
    (tmp_path / "d").mkdir()
    refused(capsys, ["simulate", "--robot", "scara", "--out", str(tmp_path / "d"), "--force"], "is a folder")
    with pytest.raises(OutputError):
        write_folder(link, lambda tmp: None, force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d", "link"] and not any((tmp_path / "d").iterdir())


def test_existing_output_refused_before_solving(tmp_path, capsys, monkeypatch, truth):
    def never(*a, **k):
        raise AssertionError("solved although the output exists")

    monkeypatch.setattr(calib.IdentificationProblem, "solve", never)
    calib.save_measurements(tmp_path / "m.npz", truth[0])
    (tmp_path / "out").mkdir()
    refused(capsys, ["identify", "--robot", "scara", "--data", str(tmp_path / "m.npz"), "--out",
                      str(tmp_path / "out")], "already exists")


# -- 3. numerical safety -------------------------------------------------------------------------------


def test_two_metre_wrong_linkrefused(tmp_path, capsys):
    """Measurements of a SCARA whose first link is 2.45 m, identified with the 0.45 m URDF."""
    wrong = tmp_path / "wrong.urdf"
    wrong.write_text(SCARA_TEXT.replace('<origin xyz="0.45 0 0"', '<origin xyz="2.45 0 0"'))
    data = tmp_path / "m.npz"
    assert main(["simulate", "--urdf", str(wrong), "--poses", "40", "--out", str(data)]) == 0
    capsys.readouterr()
    err = _identifyrefused(capsys, tmp_path, lambda p: p.write_bytes(data.read_bytes()))
    assert any(s in err for s in ("beyond sane bounds", "did not converge", "still misses the data")), err


def test_inconsistent_data_not_exported(tmp_path, capsys, truth):
    """One pose's joint 1 value off by 0.5 rad: the fit cannot explain it; it is not exported."""
    meas = truth[0]
    pos = meas.position
    q = meas.q.copy()
    q[0, 0] += 0.5
    _identifyrefused(capsys, tmp_path, lambda p: _save(p, q, pos), "still misses the data", "mm RMS")


@pytest.mark.parametrize(
    "case, needle",
    [("nan", "non-finite"), ("raises", "solver failed"),
     ("joint_far", ("beyond sane bounds", "still misses the data"))],
)
def test_solver_failures_never_export(case, needle, tmp_path, capsys, monkeypatch, truth):
    import calib.identification.gauss_newton as gn

    def fake(fun_jac, n, scale, **kw):
        if case == "raises":
            raise np.linalg.LinAlgError("SVD did not converge")
        y = np.full(n, np.nan if case == "nan" else (0.5 if case == "joint_far" else 0.0))
        return gn.Solution(y, 0.0 if case != "nan" else np.nan, 1, 1, "fake", n)

    monkeypatch.setattr(gn, "solve", fake)
    meas = truth[0]
    err = _identifyrefused(capsys, tmp_path, lambda p: _save(p, meas.q, meas.position))
    assert any(n in err for n in ((needle,) if isinstance(needle, str) else needle)), err


def test_budget_spent_is_a_warning_not_a_refusal(tmp_path, capsys, monkeypatch, truth):
    """A fit still improving when its evaluation budget is spent keeps its best point, exports, and
    says so in one warning line, kept in result.json (issue 17: never "the maximum number of
    function evaluations is exceeded" for legitimate data)."""
    import calib.identification.solver

    monkeypatch.setattr(calib.identification.solver, "MAX_NFEV", 2)
    meas = truth[0]
    data, out = tmp_path / "data.npz", tmp_path / "out"
    _save(data, meas.q, meas.position)
    assert main(["identify", "--urdf", str(SCARA), "--data", str(data), "--out", str(out), "--model", "full"]) == 0
    err = capsys.readouterr().err
    assert err.count("warning: the final fit was still improving") == 1 and "Traceback" not in err
    result = json.loads((out / "result.json").read_text())
    assert any(w.startswith("the final fit was still improving") for w in result["warnings"])
    assert result["solver_status"] == 0 and not result["solver_success"]


# -- argument validation -------------------------------------------------------------------------------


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


# -- other commands: compensate, robots ------------------------------------------------------------


@pytest.fixture(scope="module")
def calibration(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    assert main(["simulate", "--robot", "scara", "--errors", "seed", "--grid", "6x6x1", "--out", str(d / "m.npz")]) == 0
    assert main(["identify", "--robot", "scara", "--data", str(d / "m.npz"), "--out", str(d / "cal")]) == 0
    return d / "cal"


def _copy_calibration(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


@pytest.mark.parametrize(
    "case, needle",
    [
        ("no_folder", "no such calibration folder"),
        ("bad_json", "result.json"),
        ("hostile_urdf", "DTD or entity"),
        ("nan_targets", "NaN or inf"),
        ("targets_2d", "N x 3"),
    ],
)
def test_compensate_refusals(case, needle, calibration, tmp_path, capsys):
    cal = _copy_calibration(calibration, tmp_path / "cal")
    targets = tmp_path / "t.npz"
    np.savez(targets, position=np.array([[0.5, 0.2, 0.3], [0.4, 0.1, 0.3]]))
    if case == "no_folder":
        cal = tmp_path / "none"
    elif case == "bad_json":
        (cal / "result.json").write_text("{ not json")
    elif case == "hostile_urdf":
        text = (cal / "calibrated.urdf").read_text()
        (cal / "calibrated.urdf").write_text(text.replace("<robot", '<!DOCTYPE r [<!ENTITY x "1">]>\n<robot', 1))
    elif case == "nan_targets":
        np.savez(targets, position=np.array([[0.5, np.nan, 0.3]]))
    elif case == "targets_2d":
        np.savez(targets, position=np.zeros((3, 2)))
    before = snapshot(tmp_path)
    out = tmp_path / "c.npz"
    refused(capsys, ["compensate", "--calibration", str(cal), "--targets", str(targets), "--out", str(out)], needle)
    assert not out.exists() and snapshot(tmp_path) == before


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


def test_write_file_into_missing_folder(tmp_path):
    """write_file into a folder that does not exist fails cleanly."""
    with pytest.raises(calib.CalibError, match="does not exist"):
        write_file(tmp_path / "no" / "m.npz", lambda tmp: None)
    assert not os.path.exists(tmp_path / "no")


@pytest.mark.parametrize("case, needle", [("no_folder", "no such calibration folder"), ("no_data", "no such file"),
                                          ("nan_data", "NaN or inf"), ("exists", "already exists")])
def test_report_refusals(case, needle, calibration, tmp_path, capsys, truth):
    cal = _copy_calibration(calibration, tmp_path / "cal")
    data, out = tmp_path / "m.npz", tmp_path / "rep"
    meas = truth[0]
    q = meas.q.copy()
    if case == "nan_data":
        q[2, 0] = np.nan
    _save(data, q, meas.position)
    if case == "no_folder":
        cal = tmp_path / "none"
    elif case == "no_data":
        data = tmp_path / "none.npz"
    elif case == "exists":
        out.mkdir()
    before = snapshot(tmp_path)
    refused(capsys, ["report", "--calibration", str(cal), "--data", str(data), "--out", str(out)], needle)
    assert out.exists() == (case == "exists") and snapshot(tmp_path) == before


def test_report_and_compensate_never_overwrite_their_inputs(calibration, tmp_path, capsys, truth):
    """--force must not let an output replace (or a folder output swallow) an input."""
    cal = _copy_calibration(calibration, tmp_path / "cal")
    data, targets = tmp_path / "m.npz", tmp_path / "t.npz"
    meas = truth[0]
    _save(data, meas.q, meas.position)
    np.savez(targets, position=np.array([[0.5, 0.2, 0.3]]))
    before = snapshot(tmp_path)
    refused(capsys, ["report", "--calibration", str(cal), "--data", str(data), "--out", str(cal), "--force"],
             "holds the input")
    refused(capsys, ["compensate", "--calibration", str(cal), "--targets", str(targets), "--out", str(targets),
                      "--force"], "holds the input")
    assert snapshot(tmp_path) == before


# -- issue 10: nothing lost, nothing silently wrong ------------------------------------------------


def test_force_never_deletes_a_folder_calib_did_not_write(tmp_path, capsys, truth):
    """`--out thesis/ --force` on the user's folder deleted thesis.tex; a calib output holding a
    user's file too; a folder output over a regular file made it a folder (and left .old copies)."""
    data = tmp_path / "m.npz"
    calib.save_measurements(data, truth[0])
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "thesis.tex").write_text("\\chapter{mine}")
    argv = ["identify", "--robot", "scara", "--data", str(data), "--model", "full"]
    before = snapshot(tmp_path)
    for force in ([], ["--force"]):
        refused(capsys, [*argv, "--out", str(thesis), *force], "not written by calib", "whatever --force")
    assert snapshot(tmp_path) == before
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 0
    manifest = (out / "calib-manifest.json").read_text()
    assert '"calibrated.urdf"' in manifest and '"result.json"' in manifest and '"nominal.urdf"' in manifest
    (out / "notes.txt").write_text("my notes")
    capsys.readouterr()
    refused(capsys, [*argv, "--out", str(out), "--force"], "notes.txt, which calib did not write")
    assert (out / "notes.txt").read_text() == "my notes"
    plain = tmp_path / "results.txt"
    plain.write_text("a file")
    before = snapshot(tmp_path)
    refused(capsys, [*argv, "--out", str(plain), "--force"], "is a file, not a folder")
    with pytest.raises(OutputError, match="is a file"):
        write_folder(plain, lambda tmp: None, force=True)
    assert snapshot(tmp_path) == before and plain.is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no hidden .old copies


def test_force_never_replaces_a_file_calib_did_not_write(tmp_path, capsys):
    mine = tmp_path / "m.npz"
    np.savez(mine, q=np.zeros((2, 3)))
    before = mine.read_bytes()
    refused(capsys, ["simulate", "--robot", "scara", "--out", str(mine), "--force"], "not written by calib")
    with pytest.raises(OutputError, match="not written by calib"):
        write_file(mine, lambda tmp: tmp.write_bytes(b"x"), force=True)
    assert mine.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]


def test_robot_urdf_chosen_by_name_is_an_input(tmp_path, capsys, monkeypatch, truth):
    """`--robot scara --out robots --force` deleted robots/scara.urdf."""
    robots = tmp_path / "robots"
    robots.mkdir()
    (robots / "scara.urdf").write_text(SCARA_TEXT)
    monkeypatch.setattr(calib.robot, "ROBOTS_DIR", robots)
    data = tmp_path / "m.npz"
    calib.save_measurements(data, truth[0])
    before = snapshot(tmp_path)
    err = refused(capsys, ["identify", "--robot", "scara", "--data", str(data), "--out", str(robots), "--force"],
                  "holds the input")
    assert "scara.urdf" in err
    refused(capsys, ["simulate", "--robot", "scara", "--out", str(robots / "scara.urdf"), "--force"],
            "holds the input")
    assert snapshot(tmp_path) == before


def test_compensate_and_report_never_overwrite_the_nominal_urdf_or_the_calibration(tmp_path, capsys, truth):
    """`compensate --out <the nominal URDF result.json points to> --force` overwrote it."""
    urdf, data, targets = tmp_path / "r.urdf", tmp_path / "m.npz", tmp_path / "t.npz"
    urdf.write_text(SCARA_TEXT)
    calib.save_measurements(data, truth[0])
    np.savez(targets, position=truth[0].position[:2])
    cal = tmp_path / "cal"
    assert main(["identify", "--urdf", str(urdf), "--data", str(data), "--out", str(cal)]) == 0
    capsys.readouterr()
    before = snapshot(tmp_path)
    comp = ["compensate", "--calibration", str(cal), "--targets", str(targets), "--force", "--out"]
    refused(capsys, [*comp, str(urdf)], "holds the input")
    for name in ("result.json", "calibrated.urdf", "nominal.urdf", "commands.npz"):
        refused(capsys, [*comp, str(cal / name)], "inside the input folder")
    refused(capsys, ["report", "--calibration", str(cal), "--data", str(data), "--force", "--out", str(tmp_path)],
            "holds the input")
    assert snapshot(tmp_path) == before


def test_sigterm_during_report_leaves_nothing(calibration, tmp_path, capsys, monkeypatch, truth):
    """SIGTERM (like Ctrl-C) removes the temporary folder and exits 143; an existing report stays."""
    import signal

    import calib.report.page

    data, out = tmp_path / "m.npz", tmp_path / "rep"
    _save(data, truth[0].q, truth[0].position)
    argv = ["report", "--calibration", str(calibration), "--data", str(data), "--out", str(out)]

    def term(d):
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("SIGTERM did not interrupt")

    for existing in (False, True):
        if existing:
            assert main(argv) == 0
        before = snapshot(tmp_path)
        monkeypatch.setitem(calib.report.page._PLOTTERS, "errors", term)
        assert main([*argv, "--force"]) == 143
        monkeypatch.undo()
        err = capsys.readouterr().err
        assert "terminated; nothing written" in err and "Traceback" not in err
        assert snapshot(tmp_path) == before and sorted(p.name for p in tmp_path.iterdir()) == sorted(
            ["m.npz", *(["rep"] if existing else [])])
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL or callable(signal.getsignal(signal.SIGTERM))


def _csv(meas, names, units="m", angles="rad", robot=None) -> str:
    """A campaign as CSV text, points in ``units`` and revolute joints in ``angles``."""
    q = meas.q.copy()
    if angles == "deg":
        for c, n in enumerate(names):
            if robot.chain[robot.chain_names.index(n)].kind != "prismatic":
                q[:, c] = np.degrees(q[:, c])
    if units == "mm":
        for c, n in enumerate(names):
            if robot.chain[robot.chain_names.index(n)].kind == "prismatic":
                q[:, c] *= 1e3
    pos = meas.position * (1e3 if units == "mm" else 1.0)
    lines = [",".join([*names, "x", "y", "z"])]
    lines += [",".join(repr(float(v)) for v in [*qi, *pi]) for qi, pi in zip(q, pos, strict=True)]
    return "\n".join(lines) + "\n"


def test_report_reads_the_data_as_identify_did(tmp_path, capsys, scara_robot, truth):
    """A mm/degree CSV that identify read with --units mm --angles deg: report read metres and
    radians ('after 1.6e+06 mm', exit 0). It now reuses result.json's data_options."""
    meas = truth[0]
    data, cal, rep = tmp_path / "m.csv", tmp_path / "cal", tmp_path / "rep"
    data.write_text(_csv(meas, scara_robot.chain_names, "mm", "deg", scara_robot))
    assert main(["identify", "--robot", "scara", "--data", str(data), "--out", str(cal), "--units", "mm",
                 "--angles", "deg", "--model", "full"]) == 0
    result = calib.CalibrationResult.load(cal / "result.json")
    assert result.data_options == {"units": "mm", "angles": "deg"}
    capsys.readouterr()
    assert main(["report", "--calibration", str(cal), "--data", str(data), "--out", str(rep)]) == 0
    out = capsys.readouterr().out
    r = calib.report.data.compute(cal, data)
    rms_after = float(np.sqrt(np.mean(r.norm(r.error_after) ** 2)))
    assert rms_after == pytest.approx(result.rms_after, rel=1e-6, abs=1e-12) and rms_after < 1e-9
    assert "after" in out and "e+0" not in out
    # an explicit --units overrides (and is then refused by identify's unit checks, not silently wrong)
    with pytest.raises(calib.DataError, match="millimetres"):
        calib.report.data.compute(cal, data, units="m")


def _pose_campaign(robot, n, seed, n_markers=1, pose=False):
    """A simulated campaign of ``robot`` with pose data or several markers (known truth)."""
    from calib.model.sampling import sample_joints
    from calib.simulation import random_errors, random_instrument

    rng = np.random.default_rng(seed)
    ev = calib.KinematicEvaluator(robot, tool_rotation=pose, n_markers=n_markers)
    lay0 = calib.ParameterLayout.for_robot(robot)
    x0 = random_errors(robot, rng)
    x = np.zeros(ev.layout.size)
    for k in range(lay0.n_joints):
        x[ev.layout.joint_slice(k)] = x0[lay0.joint_slice(k)]
    for m in range(n_markers):
        x[ev.layout.marker_slice(m)] = rng.uniform(-0.05, 0.05, 3)
    ev.set_parameters(x, random_instrument(rng))
    qv = sample_joints(robot, n, rng)
    p, R, _, _ = ev.measure(robot.configurations(robot.chain_names, qv), jacobian=False)
    names = tuple(robot.chain_names)
    if pose:
        T = np.tile(np.eye(4), (n, 1, 1))
        T[:, :3, :3], T[:, :3, 3] = R, p[:, 0]
        return calib.Measurements(q=qv, joint_names=names, pose=T)
    p[::4, 1] = np.nan  # marker 2 not seen at every 4th pose
    return calib.Measurements(q=qv, joint_names=names, position=p)


@pytest.mark.parametrize("kind", ["pose", "markers"])
def test_report_handles_pose_and_multi_marker_data(kind, tmp_path, capsys, ur5):
    """Before: 'nominal URDF does not match ... wrong --urdf?' for every pose or marker campaign."""
    meas = _pose_campaign(ur5, 40, seed=3, n_markers=2 if kind == "markers" else 1, pose=kind == "pose")
    result = calib.identify(ur5, meas, model="full")
    data, cal, rep = tmp_path / "m.npz", tmp_path / "cal", tmp_path / "rep"
    calib.save_measurements(data, meas)
    calib.save_calibration(cal, ur5, result)
    assert main(["report", "--calibration", str(cal), "--data", str(data), "--out", str(rep)]) == 0
    out = capsys.readouterr().out
    r = calib.report.data.compute(cal, data)
    rms_b = float(np.sqrt(np.mean(r.norm(r.error_before) ** 2)))
    rms_a = float(np.sqrt(np.mean(r.norm(r.error_after) ** 2)))
    assert rms_a < 1e-9 < 1e-3 < rms_b
    page = (rep / "report.html").read_text()
    if kind == "pose":
        assert r.rotation_after.max() < 1e-9 < 1e-4 < r.rotation_before.max()
        assert "orientation error RMS before" in out and "orientation error RMS" in page
    else:
        assert len(r.measured) == 80 - 10 and set(r.marker.tolist()) == {1, 2}
        assert "marker 2: RMS before / after (30 points)" in page and "2 markers" in out


@pytest.mark.parametrize(
    "case, needle",
    [
        ("scaled", "pose 4 (index 3): the pose's rotation is not orthonormal"),
        ("bottom_row", "pose 4 (index 3): the pose's bottom row is [0.0, 0.0, 0.1, 1.0]"),
        ("noise", "not orthonormal (max |R^T R - I| ="),
        ("zero", "not orthonormal"),
        ("reflection", "pose 4 (index 3): the pose's rotation is a reflection (det = -1"),
        ("nan", "pose contains NaN or inf (at pose 4 (index 3))"),
    ],
)
def test_pose_matrices_are_validated(case, needle, tmp_path, capsys, ur5):
    meas = _pose_campaign(ur5, 30, seed=4, pose=True)
    T = meas.pose.copy()
    if case == "scaled":
        T[3, :3, :3] *= 2
    elif case == "bottom_row":
        T[3, 3] = [0.0, 0.0, 0.1, 1.0]
    elif case == "noise":
        T[3:, :3, :3] += 1e-3 * np.random.default_rng(0).standard_normal((27, 3, 3))
    elif case == "zero":
        T[3, :3, :3] = 0.0
    elif case == "reflection":
        T[3, :3, 2] *= -1
    elif case == "nan":
        T[3, 0, 0] = np.nan
    _identifyrefused(capsys, tmp_path,
                     lambda p: np.savez(p, q=meas.q, joint_names=np.array(meas.joint_names), pose=T), needle,
                     urdf=ur5.urdf_path, extra=["--tool", "tool0"])
    T_ok = meas.pose.copy()
    T_ok[:, :3, :3] += 1e-9  # round-off of a file: accepted (tolerance 1e-6)
    calib.Measurements(q=meas.q, joint_names=meas.joint_names, pose=T_ok)


def test_non_regular_or_huge_input_refused(tmp_path, capsys, monkeypatch, truth):
    """`--data /dev/zero` or `--urdf /dev/zero` grew to 8.5 GB; a FIFO hung."""
    calib.save_measurements(tmp_path / "m.npz", truth[0])
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    out = str(tmp_path / "out")
    for argv in (["--robot", "scara", "--data", "/dev/zero"],
                 ["--urdf", "/dev/zero", "--data", str(tmp_path / "m.npz")],
                 ["--robot", "scara", "--data", str(fifo)]):
        refused(capsys, ["identify", *argv, "--out", out], "not a regular file")
    refused(capsys, ["report", "--calibration", str(tmp_path), "--data", "/dev/zero", "--out", out],
            "result.json: no such file")
    monkeypatch.setattr(calib._util.files, "MAX_DATA_BYTES", 1000)
    refused(capsys, ["identify", "--robot", "scara", "--data", str(tmp_path / "m.npz"), "--out", out],
            "more than the", "calib reads")
    monkeypatch.setattr(calib._util.files, "MAX_TEXT_BYTES", 1000)
    refused(capsys, ["simulate", "--urdf", str(SCARA), "--out", str(tmp_path / "s.npz")], "more than the")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz", "pipe.npz"]


@pytest.mark.parametrize(
    "content, needle",
    [
        (bytes(range(7, 71)) * 3, "no zip archive header"),
        (b"joint1,joint2,joint3,x,y,z\n0,0,0,1,2,3\n", "looks like CSV text; name it .csv"),
        (b"", "is empty, not an npz file"),
        (b"\x93NUMPY\x01\x00v\x00{'descr': '<f8'}", "single .npy array"),
    ],
    ids=["random_bytes", "csv_named_npz", "empty", "npy"],
)
def test_non_zip_input_says_what_it_is_not(content, needle, tmp_path, capsys):
    """Every non-zip input was reported as 'contains pickled or object arrays'."""
    err = _identifyrefused(capsys, tmp_path, lambda p: p.write_bytes(content), needle)
    assert "pickled" not in err
    (tmp_path / "d.txt").write_bytes(b"joint1,x,y,z\n0,1,2,3\n")
    refused(capsys, ["identify", "--robot", "scara", "--data", str(tmp_path / "d.txt"), "--out",
                     str(tmp_path / "o")], "looks like CSV text")


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda d: [1, 2], "expected a JSON object"),
        (lambda d: {**d, "instrument_T_base": [[1, 0, 0], [0, 1, 0]]}, "instrument_T_base"),
        (lambda d: {**d, "instrument_T_base": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]},
         "not a rigid transform"),
        (lambda d: {**d, "parameters": "many"}, "parameters must be"),
        (lambda d: {**d, "parameters": [{**d["parameters"][0], "value": "0.1"}] + d["parameters"][1:]},
         "must be a finite number"),
        (lambda d: {**d, "parameters": d["parameters"][:-2]}, "parameters do not match"),
        (lambda d: {**d, "n_markers": "two"}, "n_markers must be an integer"),
        (lambda d: {**d, "n_markers": 3}, "measured_point_2"),
        (lambda d: {**d, "measurement": "laser"}, "measurement must be"),
        (lambda d: {**d, "components": 7}, "components must be"),
        (lambda d: {k: v for k, v in d.items() if k != "rms_after"}, "rms_after"),
        (lambda d: {**d, "unexpected": 1}, "unexpected"),
        (lambda d: {**d, "data_options": {"units": "furlong"}}, "data_options"),
        (lambda d: {**d, "urdf_path": 5}, "urdf_path"),
        (lambda d: {**d, "joint_ranges": {"joint1": "wide"}}, "joint_ranges"),
        (lambda d: {**d, "identifiability": {"absorbed_by": {"tool.y": 3}}}, "identifiability.absorbed_by"),
    ],
)
def test_hand_broken_result_json_is_one_line(edit, needle, calibration, tmp_path, capsys, truth):
    """A hand-edited result.json gave a traceback in report and compensate."""
    import json

    cal = _copy_calibration(calibration, tmp_path / "cal")
    d = json.loads((cal / "result.json").read_text())
    (cal / "result.json").write_text(json.dumps(edit(d)))
    data, targets = tmp_path / "m.npz", tmp_path / "t.npz"
    _save(data, truth[0].q, truth[0].position)
    np.savez(targets, position=np.array([[0.5, 0.2, 0.0]]))
    before = snapshot(tmp_path)
    refused(capsys, ["report", "--calibration", str(cal), "--data", str(data), "--out", str(tmp_path / "r")], needle)
    refused(capsys, ["compensate", "--calibration", str(cal), "--targets", str(targets), "--out",
                     str(tmp_path / "c.npz")], needle)
    assert snapshot(tmp_path) == before


def test_csv_with_byte_order_mark(tmp_path, capsys, scara_robot, truth):
    """Spreadsheets save UTF-8 with a BOM: it failed with 'marker 1 needs x1, y1, z1'."""
    text = _csv(truth[0], scara_robot.chain_names)
    data = tmp_path / "m.csv"
    data.write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    meas = calib.load_measurements(data)
    assert meas.joint_names == ("joint1", "joint2", "joint3") and np.array_equal(meas.q, truth[0].q)
    assert main(["identify", "--robot", "scara", "--data", str(data), "--out", str(tmp_path / "o"),
                 "--model", "full"]) == 0


def test_csv_errors_name_file_line_and_column(tmp_path, capsys, truth):
    """'row 5, column 1' meant file line 7, column 8; a NaN in a pose gave no row number."""
    meas = truth[0]
    q = meas.q.astype(object)
    q[4, 1] = "nan"  # 5th data row: file line 7 (a comment line and the header before it)
    lines = ["# campaign of 2026-12-01", "x,y,z,joint1,joint2,joint3"]
    lines += [",".join(map(str, [*p, *qi])) for p, qi in zip(meas.position, q, strict=True)]
    data = tmp_path / "m.csv"
    data.write_text("\n".join(lines) + "\n")
    refused(capsys, ["identify", "--robot", "scara", "--data", str(data), "--out", str(tmp_path / "o")],
            "q contains NaN or inf (first at line 7, column 5 (E, joint2))")
    q = meas.q.copy()
    q[0, 0] = -1.9
    lines = lines[:2] + [",".join(map(str, [*p, *qi])) for p, qi in zip(meas.position, q, strict=True)]
    data.write_text("\n".join(lines) + "\n")
    refused(capsys, ["identify", "--robot", "scara", "--data", str(data), "--out", str(tmp_path / "o"), "--strict"],
            "joint 'joint1' = -1.9 rad at line 3 is outside its limits")
    T = np.tile(np.eye(4), (3, 1, 1))
    T[1, 2, 3] = np.nan
    with pytest.raises(calib.DataError, match=r"pose contains NaN or inf \(at pose 2 \(index 1\)\)"):
        calib.Measurements(q=np.zeros((3, 1)), joint_names=["joint1"], pose=T)
    pose_csv = tmp_path / "p.csv"
    pose_csv.write_text("joint1,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n0.1,0,0,,0,0,0,1\n")
    with pytest.raises(calib.DataError, match="line 3: the position of a pose is empty"):
        calib.load_measurements(pose_csv)


def test_duplicated_rows_warn_and_share_a_group(tmp_path, capsys, truth):
    meas = truth[0]
    rows = np.r_[np.arange(30), [4, 4, 9]]
    dup = meas.subset(rows)
    groups = dup.duplicate_groups()
    assert groups.tolist()[:30] == list(range(30)) and groups.tolist()[30:] == [4, 4, 9]
    assert len(np.unique(meas.duplicate_groups())) == 30
    data = tmp_path / "m.npz"
    calib.save_measurements(data, dup)
    assert main(["identify", "--robot", "scara", "--data", str(data), "--out", str(tmp_path / "o"),
                 "--model", "full"]) == 0
    err = capsys.readouterr().err
    assert "warning: 3 pose(s) repeat an earlier pose exactly (first: pose 31 (index 30) = pose 5 (index 4))" in err


TURNTABLE = """<?xml version="1.0"?>
<robot name="turntable"><link name="base"/><link name="plate"/><link name="tip"/>
<joint name="table" type="revolute"><parent link="base"/><child link="plate"/><origin xyz="0 0 0.2"/>
<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
<joint name="tip_joint" type="fixed"><parent link="plate"/><child link="tip"/><origin xyz="0.3 0.05 0.02"/></joint>
</robot>
"""


def test_one_joint_robot_end_to_end_and_noise_relative_tolerance(tmp_path, capsys):
    """A turntable crashed simulate (IndexError); identify then refused it ('no joint parameter');
    compensate printed '0 converged (max residual 0 m)' and judged against 1e-10 m."""
    urdf, data, cal = tmp_path / "t.urdf", tmp_path / "m.npz", tmp_path / "cal"
    urdf.write_text(TURNTABLE)
    assert main(["simulate", "--urdf", str(urdf), "--poses", "30", "--noise", "1e-5", "--seed", "2",
                 "--out", str(data)]) == 0
    assert main(["identify", "--urdf", str(urdf), "--data", str(data), "--out", str(cal), "--model", "full"]) == 0
    out, err = capsys.readouterr()
    assert "note: no campaign of this chain determines a joint parameter" in err and "Traceback" not in err
    c = calib.load_calibration(cal)
    assert 5e-6 < c.result.noise_estimate < 2e-5 and c.result.rms_after < 2e-5
    # targets the calibrated turntable reaches up to 2 um (less than its noise): reached
    qv = np.linspace(-2, 2, 6)[:, None]
    p = c.positions(["table"], qv) + np.array([0.0, 0.0, 2e-6])
    targets = tmp_path / "t.npz"
    np.savez(targets, position=p)
    assert main(["compensate", "--calibration", str(cal), "--targets", str(targets), "--out",
                 str(tmp_path / "c.npz")]) == 0
    out = capsys.readouterr().out
    assert "the calibration's noise estimate" in out and "6 converged" in out and "all reached" in out
    assert main(["compensate", "--calibration", str(cal), "--targets", str(targets), "--tol", "1e-10", "--out",
                 str(tmp_path / "c2.npz")]) == 0
    out = capsys.readouterr().out
    assert "none converged" in out and "max residual 0 m" not in out and "largest miss 1.9" in out
    assert main(["report", "--calibration", str(cal), "--data", str(data), "--out", str(tmp_path / "r")]) == 0


def test_summary_units_by_magnitude_and_identified_or_absorbed(calibration):
    """The summary listed tool.y as identified and as absorbed ('x-702'); noise '2.29e+03 um'."""
    import dataclasses

    from calib._util.text import length

    result = calib.load_calibration(calibration).result
    assert [length(v) for v in (2.29e-3, 1.6, 3.2e-5, 4e-10, 0.0)] == ["2.29 mm", "1.6 m", "32 um", "0.4 nm", "0 m"]
    nat = dict(result.identifiability)
    nat["absorbed_by"] = {**nat["absorbed_by"], "tool.y": {"joint2.rz": -702.0}}
    params = [dataclasses.replace(p, value=p.value + (1e-3 if p.name == "tool.y" else 0.0))
              for p in result.parameters]
    text = calib.summary(dataclasses.replace(result, identifiability=nat, noise_estimate=2.29e-3, parameters=params))
    table, aliases = text.split("determined only in combination")
    assert "noise estimate 2.29 mm" in table and "e+0" not in text
    assert "tool.y" not in table and "tool.y" in aliases


def test_simulate_writes_csv_when_asked(tmp_path, capsys):
    """`simulate --out x.csv` wrote an npz under a .csv name."""
    out = tmp_path / "m.csv"
    assert main(["simulate", "--robot", "scara", "--poses", "20", "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("# written by calib") and text.splitlines()[1] == "joint1,joint2,joint3,x,y,z"
    back = calib.load_measurements(out)
    npz = tmp_path / "m.npz"
    assert main(["simulate", "--robot", "scara", "--poses", "20", "--out", str(npz)]) == 0
    ref = calib.load_measurements(npz)
    assert np.array_equal(back.q, ref.q) and np.array_equal(back.position, ref.position)  # 17 digits: exact
    assert main(["simulate", "--robot", "scara", "--poses", "20", "--seed", "1", "--out", str(out), "--force"]) == 0
    # an npz is in m and rad: CSV reading options for it are refused, not ignored
    refused(capsys, ["identify", "--robot", "scara", "--data", str(npz), "--out", str(tmp_path / "o"), "--units",
                     "mm"], "apply to CSV files")
    refused(capsys, ["compensate", "--calibration", str(tmp_path), "--targets", str(npz), "--out",
                     str(tmp_path / "c.csv")], "compensate writes an .npz")


@pytest.mark.parametrize("name", ["kinova", "talos_left_arm"])
def test_every_curated_robot_has_a_default_tool(name):
    if name not in calib.known_robots():
        pytest.skip("example-robot-data not installed")
    robot = calib.load_robot(robot=name)
    assert robot.tool and len(robot.chain) >= 6


def test_api_calibration_from_urdf_text_is_self_contained(tmp_path, capsys, truth):
    """load_robot(text) treated the text as a path; a calibration from a URDF string could not be
    reported (the nominal URDF was not saved)."""
    robot = calib.load_robot(SCARA_TEXT)
    assert robot.urdf_path is None and calib.robot_from_xml is calib.robot.robot_from_xml
    meas = truth[0]
    result = calib.identify(robot, meas, model="full")
    calib.save_calibration(tmp_path / "cal", robot, result)
    data = tmp_path / "m.npz"
    calib.save_measurements(data, meas)
    assert main(["report", "--calibration", str(tmp_path / "cal"), "--data", str(data), "--out",
                 str(tmp_path / "rep")]) == 0
    assert (tmp_path / "cal" / "nominal.urdf").read_text() == SCARA_TEXT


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


def test_mimic_joint_follows_its_primary(tmp_path, capsys):
    """A <mimic> joint was calibrated as independent and held at 0 when not in the data, so a
    perfect robot logged without its mimic joint was refused."""
    from conftest import arm_urdf

    text = arm_urdf(continuous=False).replace(
        '<axis xyz="0 0.6 0.8"/>', '<axis xyz="0 0.6 0.8"/>\n    <mimic joint="j2" multiplier="-0.5" offset="0.1"/>')
    urdf, data = tmp_path / "arm.urdf", tmp_path / "m.npz"
    urdf.write_text(text)
    robot = calib.load_robot(urdf)
    assert robot.mimics == {"j3": ("j2", -0.5, 0.1)}
    assert main(["simulate", "--urdf", str(urdf), "--poses", "40", "--seed", "5", "--out", str(data)]) == 0
    meas = calib.load_measurements(data)
    assert np.allclose(meas.q[:, 2], -0.5 * meas.q[:, 1] + 0.1)
    logged = tmp_path / "logged.npz"  # the robot's log has no column for the mimic joint
    np.savez(logged, q=meas.q[:, :2], joint_names=np.array(["j1", "j2"]), position=meas.position)
    cal = tmp_path / "cal"
    assert main(["identify", "--urdf", str(urdf), "--data", str(logged), "--out", str(cal), "--model", "full"]) == 0
    out, err = capsys.readouterr()
    assert "'j3' is not in the data" not in err
    result = calib.CalibrationResult.load(cal / "result.json")
    assert result.rms_after < 1e-9
    # the mimic's column, when given, must agree with the coupling
    q = meas.q.copy()
    q[6, 2] += 0.05
    np.savez(tmp_path / "bad.npz", q=q, joint_names=np.array(["j1", "j2", "j3"]), position=meas.position)
    refused(capsys, ["identify", "--urdf", str(urdf), "--data", str(tmp_path / "bad.npz"), "--out",
                     str(tmp_path / "o")], "joint 'j3' mimics 'j2' (j3 = -0.5 j2 + 0.1", "pose 7 (index 6)")
    # compensation moves j1, j2; j3 follows
    c = calib.load_calibration(cal)
    qv = meas.q[:5, :2] + 0.05
    targets = c.positions(["j1", "j2"], qv)
    res = calib.compensate(c, targets, q_seed=meas.q[:5, :2], joint_names=["j1", "j2"])
    assert res.all_converged and res.residual.max() <= 1e-10
    assert np.abs(c.positions(["j1", "j2"], res.q) - targets).max() < 1e-9


def test_python_api_protects_inputs_too(calibration, tmp_path, truth):
    """save_calibration and write_report (the API) never replace an input, even with force."""
    import calib.report.page

    cal = _copy_calibration(calibration, tmp_path / "cal")
    robot = calib.load_robot(cal / "nominal.urdf")
    result = calib.load_calibration(cal).result
    data = tmp_path / "m.npz"
    _save(data, truth[0].q, truth[0].position)
    before = snapshot(tmp_path)
    with pytest.raises(OutputError, match="holds the input"):
        calib.save_calibration(cal, robot, result, force=True)
    with pytest.raises(OutputError, match="holds the input"):
        calib.report.write_report(cal, cal, data, force=True)
    assert snapshot(tmp_path) == before


def test_point_on_the_joint_axis_asks_for_the_tool_offset(tmp_path, capsys):
    """A turntable whose tool link origin is on its axis: the nominal point does not move, so the
    instrument cannot be registered from it; the refusal says to give --tool-offset, which works."""
    urdf = tmp_path / "t.urdf"
    urdf.write_text('<robot name="t"><link name="b"/><link name="p"/><joint name="j" type="revolute"><parent link="b"/>'
                    '<child link="p"/><origin xyz="0.3 0 0.1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" '
                    'effort="1" velocity="1"/></joint></robot>')
    data = tmp_path / "t.npz"
    assert main(["simulate", "--urdf", str(urdf), "--poses", "20", "--noise", "1e-5", "--out", str(data)]) == 0
    capsys.readouterr()
    refused(capsys, ["identify", "--urdf", str(urdf), "--data", str(data), "--out", str(tmp_path / "o")],
            "--tool-offset")
    assert not (tmp_path / "o").exists()
    assert main(["identify", "--urdf", str(urdf), "--data", str(data), "--out", str(tmp_path / "o"),
                 "--tool-offset", "0.05,0,0.02"]) == 0
    assert json.loads((tmp_path / "o" / "result.json").read_text())["rms_after"] < 1e-4
