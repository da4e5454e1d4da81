"""Nothing lost: outputs are written atomically (a failure, Ctrl-C or SIGTERM leaves nothing), replaced
only with --force and only when calib wrote them and they are unchanged, and never over an input, the
current folder, a folder or file calib did not write, or an edited copy (docs/bad-input.md).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from conftest import SCARA_TEXT, copy_calibration, refused, save_npz, snapshot

import calib
import calib._util.files
from calib._util.output import write_file, write_folder
from calib.cli.entry import main
from calib.exceptions import OutputError


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
@pytest.mark.parametrize("existing", [False, True])
def test_write_folder_failure_leaves_nothing(exc, existing, tmp_path):
    out = tmp_path / "out"
    if existing:  # an output calib wrote (with its manifest): --force may replace it
        write_folder(out, lambda tmp: (tmp / "old.txt").write_text("previous"), kind="report")
        previous = snapshot(out)

    def write(tmp):
        (tmp / "half.txt").write_text("half written")
        raise exc

    with pytest.raises(type(exc)):
        write_folder(out, write, force=True, kind="report")
    assert sorted(p.name for p in tmp_path.iterdir()) == (["out"] if existing else [])
    if existing:
        assert snapshot(out) == previous and (out / "old.txt").read_text() == "previous"


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_write_file_failure_leaves_nothing(exc, tmp_path):
    out = tmp_path / "m.npz"
    np.savez(out, **calib._util.output.npz_mark(kind="campaign"))  # an npz calib wrote: --force may replace it
    previous = out.read_bytes()

    def write(tmp):
        tmp.write_bytes(b"half")
        raise exc

    with pytest.raises(type(exc)):
        write_file(out, write, force=True, kind="campaign")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"] and out.read_bytes() == previous


def test_write_folder_final_rename_failure_restores_previous(tmp_path, monkeypatch):
    out = tmp_path / "out"
    write_folder(out, lambda tmp: (tmp / "old.txt").write_text("previous"), kind="report")
    previous = snapshot(out)
    real = Path.rename

    def rename(self, target):
        if Path(target) == out and self.name.startswith(".out.") and ".old." not in self.name:
            raise OSError(28, "No space left on device")
        return real(self, target)

    monkeypatch.setattr(Path, "rename", rename)
    with pytest.raises(calib.CalibError, match="No space left"):
        write_folder(out, lambda tmp: (tmp / "new.txt").write_text("new"), force=True, kind="report")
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
        write_folder(link, lambda tmp: None, force=True, kind="report")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d", "link"] and not any((tmp_path / "d").iterdir())


def test_existing_output_refused_before_solving(tmp_path, capsys, monkeypatch, truth):
    def never(*a, **k):
        raise AssertionError("solved although the output exists")

    monkeypatch.setattr(calib.IdentificationProblem, "solve", never)
    calib.save_measurements(tmp_path / "m.npz", truth[0])
    (tmp_path / "out").mkdir()
    refused(capsys, ["identify", "--robot", "scara", "--data", str(tmp_path / "m.npz"), "--out",
                      str(tmp_path / "out")], "already exists")


def test_write_file_into_missing_folder(tmp_path):
    """write_file into a folder that does not exist fails cleanly."""
    with pytest.raises(calib.CalibError, match="does not exist"):
        write_file(tmp_path / "no" / "m.npz", lambda tmp: None, kind="campaign")
    assert not os.path.exists(tmp_path / "no")


def test_report_and_compensate_never_overwrite_their_inputs(calibration, tmp_path, capsys, truth):
    """--force must not let an output replace (or a folder output swallow) an input."""
    cal = copy_calibration(calibration, tmp_path / "cal")
    data, targets = tmp_path / "m.npz", tmp_path / "t.npz"
    meas = truth[0]
    save_npz(data, meas.q, meas.position)
    np.savez(targets, position=np.array([[0.5, 0.2, 0.3]]))
    before = snapshot(tmp_path)
    refused(capsys, ["report", "--calibration", str(cal), "--data", str(data), "--out", str(cal), "--force"],
             "holds the input")
    refused(capsys, ["compensate", "--calibration", str(cal), "--targets", str(targets), "--out", str(targets),
                      "--force"], "holds the input")
    assert snapshot(tmp_path) == before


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
        write_folder(plain, lambda tmp: None, force=True, kind="calibration")
    assert snapshot(tmp_path) == before and plain.is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no hidden .old copies


def test_force_never_replaces_a_file_calib_did_not_write(tmp_path, capsys):
    mine = tmp_path / "m.npz"
    np.savez(mine, q=np.zeros((2, 3)))
    before = mine.read_bytes()
    refused(capsys, ["simulate", "--robot", "scara", "--out", str(mine), "--force"], "not written by calib")
    with pytest.raises(OutputError, match="not written by calib"):
        write_file(mine, lambda tmp: tmp.write_bytes(b"x"), force=True, kind="campaign")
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
    save_npz(data, truth[0].q, truth[0].position)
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


def test_python_api_protects_inputs_too(calibration, tmp_path, truth):
    """save_calibration and write_report (the API) never replace an input, even with force."""
    import calib.report.page

    cal = copy_calibration(calibration, tmp_path / "cal")
    robot = calib.load_robot(cal / "nominal.urdf")
    result = calib.load_calibration(cal).result
    data = tmp_path / "m.npz"
    save_npz(data, truth[0].q, truth[0].position)
    before = snapshot(tmp_path)
    with pytest.raises(OutputError, match="holds the input"):
        calib.save_calibration(cal, robot, result, force=True)
    with pytest.raises(OutputError, match="holds the input"):
        calib.report.write_report(cal, cal, data, force=True)
    assert snapshot(tmp_path) == before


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


def test_outputs_are_what_their_names_say(tmp_path, capsys):
    refused(capsys, ["simulate", "--robot", "scara", "--poses", "5", "--out", f"{tmp_path / 'newdir'}/"],
            "names a folder; simulate writes one file")
    assert not (tmp_path / "newdir").exists()
    refused(capsys, ["plan", "--robot", "scara", "--poses", "5", "--noise", "1e-5", "--out", str(tmp_path / "p.csv")],
            "plan writes an .npz")
    assert list(tmp_path.iterdir()) == []


def test_an_edited_copy_of_an_exported_urdf_is_the_users(tmp_path, capsys, scara_camp):
    robot, meas = scara_camp
    cal = tmp_path / "cal"
    calib.save_calibration(cal, robot, calib.identify(robot, meas))
    out = tmp_path / "r.urdf"
    argv = ["export", "--calibration", str(cal), "--format", "urdf", "--out", str(out)]
    assert main(argv) == 0 and main([*argv, "--force"]) == 0  # calib's own, unchanged: replaced
    out.write_text(out.read_text().replace("<robot", "<!-- my tweak --><robot", 1))
    capsys.readouterr()
    refused(capsys, [*argv, "--force"], "does not match its content")


def test_force_never_replaces_an_edited_file_of_a_calib_folder(tmp_path, capsys, truth):
    """Round 3, item 1: the manifest listed names only, so `identify --force` replaced a hand-edited
    calibrated.urdf (meshes added) and `demo --force` the user's own campaign saved as
    d4/scara_meas.npz; every listed file now has its digest, and a mismatch is refused, naming it."""
    data = tmp_path / "m.npz"
    calib.save_measurements(data, truth[0])
    out = tmp_path / "mycal"
    argv = ["identify", "--robot", "scara", "--data", str(data), "--model", "full", "--out", str(out)]
    assert main(argv) == 0 and main([*argv, "--force"]) == 0  # calib's own, unchanged: replaced
    for name, edit in (("calibrated.urdf", lambda t: t.replace("</robot>", "<!-- my gripper --></robot>")),
                       ("result.json", lambda t: t.replace('"robot"', '"robot" ', 1))):
        original = (out / name).read_text()
        (out / name).write_text(edit(original))
        before = snapshot(tmp_path)
        capsys.readouterr()
        refused(capsys, [*argv, "--force"], name, "changed since calib wrote it", "whatever --force")
        assert snapshot(tmp_path) == before
        (out / name).write_text(original)
    demo = tmp_path / "d4"
    from calib.cli.demo import run_demo

    run_demo(demo, report=False)
    calib.save_measurements(demo / "mine.npz", truth[0])  # the user's campaign, saved over the demo's
    (demo / "mine.npz").replace(demo / "scara_meas.npz")
    before = snapshot(tmp_path)
    refused(capsys, ["demo", "--out", str(demo), "--force"], "scara_meas.npz", "changed since calib wrote it")
    assert snapshot(tmp_path) == before


def test_force_replaces_an_output_only_by_one_of_its_kind(tmp_path, capsys, truth):
    """Round 3, item 2: `report --out calB --force` deleted the calibration calB and wrote a report
    there; `simulate --out myplan.npz --force` overwrote a plan with a campaign."""
    data = tmp_path / "m.npz"
    calib.save_measurements(data, truth[0])
    calA, calB = tmp_path / "calA", tmp_path / "calB"
    for cal in (calA, calB):
        assert main(["identify", "--robot", "scara", "--data", str(data), "--model", "full", "--out", str(cal)]) == 0
    plan = tmp_path / "myplan.npz"
    assert main(["plan", "--robot", "scara", "--poses", "6", "--noise", "1e-5", "--candidates", "200",
                 "--workspace", "100", "--out", str(plan)]) == 0
    capsys.readouterr()
    before = snapshot(tmp_path)
    refused(capsys, ["report", "--calibration", str(calA), "--data", str(data), "--out", str(calB), "--force"],
            "is a calibration (calib identify), not a report (calib report)", "whatever --force")
    refused(capsys, ["simulate", "--robot", "scara", "--poses", "8", "--out", str(plan), "--force"],
            "is a plan (calib plan), not a campaign")
    refused(capsys, ["plan", "--robot", "scara", "--poses", "6", "--noise", "1e-5", "--out", str(data), "--force"],
            "is a campaign (calib simulate, calib sockets), not a plan")
    refused(capsys, ["identify", "--robot", "scara", "--data", str(data), "--out", str(plan), "--force"],
            "is a file, not a folder")
    assert snapshot(tmp_path) == before


def test_plan_map_is_replaced_by_force_and_named_png(tmp_path, capsys):
    """Round 3, item 14: `plan --map plan.png --force` could not replace its own PNG (PNGs carried
    no mark), and `--map m.jpg` wrote PNG bytes under a JPEG name."""
    pytest.importorskip("matplotlib")
    argv = ["plan", "--robot", "scara", "--poses", "6", "--noise", "1e-5", "--candidates", "200", "--workspace",
            "100", "--out", str(tmp_path / "p.npz"), "--map", str(tmp_path / "plan.png")]
    assert main(argv) == 0
    png = (tmp_path / "plan.png").read_bytes()
    assert png.startswith(b"\x89PNG") and b"tEXtcalib\x00calib" in png
    assert main([*argv, "--force", "--seed", "2"]) == 0  # its own map, unchanged: replaced
    (tmp_path / "plan.png").write_bytes((tmp_path / "plan.png").read_bytes().replace(b"IEND", b"IEND", 1)[:-1] + b"x")
    capsys.readouterr()
    refused(capsys, [*argv, "--force"], "plan.png", "does not match its content")
    refused(capsys, [*argv[:-1], str(tmp_path / "m.jpg")], "--map writes a PNG image; give a .png name")
    assert not (tmp_path / "m.jpg").exists()
