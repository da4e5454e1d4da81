"""The day of every pose (``Measurements.day``): kept by ``subset``, written and read back by npz and CSV, a CSV
day cell that is a date, a date-time or a compact stamp read as its calendar date (the shipped laser-tracker
file's ``Timestamp`` as it is), and what is refused (docs/bad-input.md)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, SCARA, refused

import calib
from calib.data.npz import load_measurements, save_measurements

TRACKER = ROOT / "data" / "ur10-laser-tracker" / "measurements_grid.csv"


def _campaign(day, n=7):
    rng = np.random.default_rng(0)
    return calib.Measurements(q=rng.standard_normal((n, 2)), joint_names=("j1", "j2"),
                              position=rng.standard_normal((n, 3)), day=day)


@pytest.mark.parametrize("day", [np.array(["2020-07-14"] * 3 + ["2020-07-15"] * 4),
                                 np.array(["mon", "mon", "tue", "wed", "wed", "wed", "mon"]),
                                 np.array([3, 3, 5, 5, 5, 9, 9])])
def test_day_round_trips_npz_and_csv_and_subset(tmp_path, day):
    meas = _campaign(day)
    for name in ("m.npz", "m.csv"):
        save_measurements(tmp_path / name, meas, force=True)
        back = load_measurements(tmp_path / name)
        assert back.day.tolist() == day.tolist() and back.day.dtype.kind == day.dtype.kind
        assert back.joint_names == ("j1", "j2")  # the day column is not a joint
        np.testing.assert_array_equal(back.q, meas.q)
    assert meas.subset([0, 2, 6]).day.tolist() == day[[0, 2, 6]].tolist()
    assert _campaign(None).subset([1]).day is None


def test_day_cells_are_read_as_their_calendar_date(tmp_path):
    """ISO dates, date-times (T or a space, with or without seconds, a fraction, a zone) and compact stamps of 8
    and 14 digits are one day; other cells are labels as written; a mapped header name is the day column."""
    cells = ["2020-07-14", "2020-07-14T16:39:04", "2020-07-14 16:39:04", "20200714", "20200714163904",
             "2020-07-14T23:59:59.5+02:00", " 2020-07-15T00:00 ", "20200715000001", "day 3", "day 3"]
    rows = ["j1;j2;x;y;z;Timestamp"] + [f"0,{k};1;2;3;4;{c}" for k, c in enumerate(cells)]
    (tmp_path / "m.csv").write_text("\n".join(rows) + "\n")
    m = load_measurements(tmp_path / "m.csv", columns={"day": "Timestamp"})
    assert m.day.tolist() == ["2020-07-14"] * 6 + ["2020-07-15"] * 2 + ["day 3"] * 2
    assert m.joint_names == ("j1", "j2") and m.q[3, 0] == 0.3  # the dialect (; and decimal commas) unchanged


def test_the_tracker_file_reads_its_days_as_they_are():
    """``--column day=Timestamp`` on the shipped file: every pose's day is its stamp's first 8 digits (read here
    as text, independently), the 11 911 poses over 14-18 July 2020 as in its README."""
    robot = calib.load_robot(robot="ur10", tool="tool0")
    m = load_measurements(TRACKER, robot=robot, units="mm", angles="deg", joint_angles="rad",
                          columns={"x": "measurement_x", "y": "measurement_y", "z": "measurement_z",
                                   "day": "Timestamp"})
    stamps = [line.split(";", 1)[0] for line in TRACKER.read_text(encoding="utf-8").splitlines()[1:]]
    assert m.day.tolist() == [f"{s[:4]}-{s[4:6]}-{s[6:8]}" for s in stamps]
    days, counts = np.unique(m.day, return_counts=True)
    assert days.tolist() == [f"2020-07-{d}" for d in range(14, 19)] and counts.sum() == 11911
    assert "Timestamp" not in m.ignored_columns


@pytest.mark.parametrize("cell, why", [("20201345", "month must be in 1..12; read as a compact stamp of 8 digits"),
                                       ("2020-02-30", "day is out of range for month; read as ISO 8601"),
                                       ("20200714250000", "hour must be in 0..23"), ("", "empty day label")])
def test_a_bad_day_cell_is_refused_naming_file_line_and_column(tmp_path, capsys, cell, why):
    meas = calib.simulate(calib.load_robot(SCARA), 12, noise=2e-5, seed=1)
    rows = [",".join([*meas.joint_names, "x", "y", "z", "when"])]
    for i in range(len(meas)):
        rows.append(",".join([*(repr(float(v)) for v in (*meas.q[i], *meas.position[i])),
                              cell if i == 4 else "2020-07-14"]))
    (tmp_path / "m.csv").write_text("\n".join(rows) + "\n")
    err = refused(capsys, ["identify", "--urdf", str(SCARA), "--data", str(tmp_path / "m.csv"), "--column",
                           "day=when", "--out", str(tmp_path / "o")], "line 6, column 7 (G, 'when')", why)
    assert str(tmp_path / "m.csv") in err and not (tmp_path / "o").exists()


def test_day_labels_checked_as_session_labels_are(tmp_path):
    with pytest.raises(calib.DataError, match=r"day must be 7 labels \(one per row of q\), got shape \(6,\)"):
        _campaign(np.array(["a"] * 6))
    with pytest.raises(calib.DataError, match="day must be integers or strings, got non-integer numbers"):
        _campaign(np.array([1, 1, 1.5, 2, 2, 2, 2]))
    with pytest.raises(calib.DataError, match="day must be integers or strings .or numpy dates., got dtype bool"):
        _campaign(np.array([True] * 7))
    with pytest.raises(calib.DataError, match=r"day labels ' a' \(at pose 1 \(index 0\)\) and 'a' .* like one day"):
        _campaign(np.array([" a", "a", "a", "b", "b", "b", "b"]))
    with pytest.raises(calib.DataError, match="empty day label"):
        _campaign(np.array(["a"] * 6 + [" "]))
    assert _campaign(np.array([1.0] * 3 + [2.0] * 4)).day.dtype.kind == "i"  # integral floats: integers
    when = np.array(["2020-07-14T16:39:04"] * 3 + ["2020-07-15T08:00"] * 4, dtype="datetime64[s]")
    assert _campaign(when).day.tolist() == ["2020-07-14"] * 3 + ["2020-07-15"] * 4  # numpy dates: calendar dates
    (tmp_path / "m.csv").write_text("j1,j2,x,y,z,day\n" + "".join(f"0,0,1,2,3,{c}\n" for c in ["a", "a", " a", "b"]))
    with pytest.raises(calib.DataError, match=r"m.csv: day labels 'a' \(line 2\) and ' a' \(line 4\) differ only in "
                                              "spaces"):
        load_measurements(tmp_path / "m.csv")
    with pytest.raises(calib.DataError, match="day given with fixed-point data"):
        calib.Measurements(q=np.zeros((4, 2)), joint_names=("j1", "j2"), point_id=[0, 0, 1, 1], day=[1, 1, 2, 2])
    (tmp_path / "p.csv").write_text("j1,j2,point,day\n" + "".join(f"{k},0,{k // 2},1\n" for k in range(4)))
    with pytest.raises(calib.DataError, match="p.csv: a day column with fixed-point data"):
        load_measurements(tmp_path / "p.csv")


@pytest.mark.parametrize("label, back", [("20200714", "2020-07-14"), ("2020-07-14T10:00", "2020-07-14"),
                                         ("2020-13-01", "refused")])
def test_a_day_label_a_csv_would_read_as_another_is_not_written(tmp_path, label, back):
    meas = _campaign(np.array([label] * 3 + ["other"] * 4))
    with pytest.raises(calib.DataError, match=f"day label '{label}' would be read back from CSV as '{back}'"):
        save_measurements(tmp_path / "m.csv", meas)
    assert not (tmp_path / "m.csv").exists()
    save_measurements(tmp_path / "m.npz", meas)  # an .npz keeps it as it is
    assert load_measurements(tmp_path / "m.npz").day[0] == label
