"""Input files read safely: folders, devices and huge files refused unread, zip bombs, files that are not
npz archives, a CSV's byte-order mark and its errors named by file, line and column (docs/bad-input.md).
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from conftest import PANDA_SOCKETS, SCARA, campaign_csv, identify_refused, refused, save_npz

import calib
import calib._util.files
from calib.cli.entry import main


def test_data_is_a_folder(tmp_path, capsys):
    (tmp_path / "d.npz").mkdir()
    refused(capsys, ["identify", "--robot", "scara", "--data", str(tmp_path / "d.npz"), "--out",
                      str(tmp_path / "out")], "is a folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz"]


def test_npz_zip_bomb_refused_unread(tmp_path, capsys, monkeypatch, truth):
    monkeypatch.setattr(calib._util.files, "MAX_NPZ_BYTES", 1000)
    meas = truth[0]
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, meas.q, meas.position), "GiB once uncompressed")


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
    err = identify_refused(capsys, tmp_path, lambda p: p.write_bytes(content), needle)
    assert "pickled" not in err
    (tmp_path / "d.txt").write_bytes(b"joint1,x,y,z\n0,1,2,3\n")
    refused(capsys, ["identify", "--robot", "scara", "--data", str(tmp_path / "d.txt"), "--out",
                     str(tmp_path / "o")], "looks like CSV text")


def test_csv_with_byte_order_mark(tmp_path, capsys, scara_robot, truth):
    """Spreadsheets save UTF-8 with a BOM: it failed with 'marker 1 needs x1, y1, z1'."""
    text = campaign_csv(truth[0], scara_robot.chain_names)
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


def test_sockets_never_drop_placements(tmp_path, capsys):
    import shutil

    top = tmp_path / "plate"
    for name in ("high", "mid_left"):
        shutil.copytree(PANDA_SOCKETS / name, top / name)
    (top / "stray.csv").write_text("0,0,0,0,0,0,0\n0,0,0,0,0,0,0\n")
    argv = ["sockets", "--urdf", str(PANDA_SOCKETS / "panda.urdf"), "--tool", "ball_link", str(top), "--out",
            str(tmp_path / "s.npz")]
    refused(capsys, argv, "holds both socket files (stray.csv) and placement folders", "high, mid_left")
    (top / "stray.csv").unlink()
    upper = top / "high" / "HOLE_0.CSV"
    (top / "high" / "hole_0.csv").rename(upper)
    assert main(argv) == 0
    assert "4 fixed points" in capsys.readouterr().out
    refused(capsys, [*argv[:-2], "--distance", "50", "--out", str(tmp_path / "d.npz")], "--distance 50 m",
            "millimetres given for metres")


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
